"""Push-through: a contact that runs on into a void keeps its label while the TCP keeps moving along z.

When a peg drops into its bore or a plug runs on past a detent, the measured wrench vanishes but the
operator is still pushing in force mode at the controller's bounded search speed: nothing resists
yet. From force and motion alone that looks like free motion, except that it continues the contact
it follows, along that contact's normal. So a free patch right after a contact (or after a pushed
patch) whose mean velocity along the previous patch's z exceeds ``push_through_speed_mps`` takes
that patch's normal, as an anchoring push (in its own Σ, whose z follows the motion, it neither
slides nor turns). The contact may be a mere *touch*: a free patch with one sample over
the contact threshold (a chamfer brushed on the way in, diluted by the patch mean) that is followed
by motion along that sample's force becomes an anchoring contact itself, and so does a sliding patch
followed by motion along its peak force (a peg brushing the chamfer as it drops in). This runs on patches
*before* smoothing, so that a brief touch followed by a long push-through is one confident run
rather than a blip to absorb; a pushed patch's confidence is its speed margin.
"""

from __future__ import annotations

import numpy as np

from fp2.labels.config import InteractionMode, LabelConfig
from fp2.labels.modes import log_margin
from fp2.labels.patches import PatchStats


def push_through_patches(
    mode: np.ndarray, confidence: np.ndarray, normals: np.ndarray, stats: PatchStats, config: LabelConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(mode, confidence, normals, pushed)`` per patch; ``pushed`` marks the patches it relabelled.

    Args:
        mode / confidence: ``(P,)`` per-patch labels and confidences.
        normals: ``(P, 3)`` each patch's Σ z (TCP frame).
    """
    mode, confidence, normals = mode.copy(), confidence.copy(), normals.copy()
    pushed = np.zeros(len(mode), dtype=bool)
    speed_th = config.push_through_speed_mps
    if speed_th <= 0:
        return mode, confidence, normals, pushed
    free, sliding = int(InteractionMode.FREE), int(InteractionMode.SLIDING)
    for k in range(1, len(mode)):
        if mode[k] != free:
            continue
        # A touch: a free patch with one sample over the threshold, or a sliding patch (a chamfer brushed
        # while dropping in: its Σ z is ⟂ the motion by construction, so only the force can say where the
        # push went).
        touch = mode[k - 1] in (free, sliding) and stats.peak_ratio[k - 1] > 1.0
        if mode[k - 1] == free and not touch:
            continue
        z = normals[k - 1]
        if touch:
            peak = stats.peak_force_n[k - 1]
            z = peak / max(float(np.linalg.norm(peak)), 1e-12)
        speed = float(stats.vel_mean_mps[k] @ z)
        if speed <= speed_th:
            continue
        margin = float(log_margin(np.array([speed]), speed_th, config.confidence_ratio)[0])
        if touch:
            mode[k - 1], normals[k - 1], confidence[k - 1] = int(InteractionMode.ANCHORING), z, margin
        mode[k], normals[k], pushed[k], confidence[k] = int(InteractionMode.ANCHORING), z, True, margin
    return mode, confidence, normals, pushed

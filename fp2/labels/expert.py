"""A sim expert's own (Σ, S, Ŵ) as π_F's training targets, shifted by lead-the-switch like recovered labels.

Datasets recorded by ``fp2 demos`` carry what the scripted expert commanded at each step (``expert.frame``,
``expert.mask``, ``expert.wrench``). Training π_F on them (``ForcePolicyStageConfig.label_source="expert"``)
instead of on labels recovered from the measured wrench separates what label recovery loses from what π_F
cannot learn — a diagnostic, like the oracle backend: a real demo has no such columns.
"""

from __future__ import annotations

import numpy as np

from fp2.datasets.reader import EpisodeArrays
from fp2.labels.config import InteractionMode, LabelConfig
from fp2.labels.evaluate import EXPERT_FRAME_KEY, EXPERT_MASK_KEY, EXPERT_WRENCH_KEY
from fp2.labels.frames import frames_from_6d
from fp2.labels.recover import LabelError, RecoveredLabels, labels_with_targets

EXPERT_KEYS = (EXPERT_FRAME_KEY, EXPERT_MASK_KEY, EXPERT_WRENCH_KEY)


def expert_labels(episode: EpisodeArrays, config: LabelConfig, *, lead: bool = True) -> RecoveredLabels:
    """The expert's labels of one episode: Σ, S and Ŵ (zero on position axes) as commanded; a step is in
    contact where S selects any axis. ``config`` supplies the lead-the-switch horizon and release fraction."""
    missing = [k for k in EXPERT_KEYS if k not in episode.arrays]
    if missing:
        raise LabelError(
            f"episode {episode.episode_index}: no {missing} features; expert labels need a sim dataset "
            "recorded by `fp2 demos` (use label_source=recovered for any other)"
        )
    mask = (np.asarray(episode[EXPERT_MASK_KEY], dtype=np.float64) >= 0.5).astype(np.float64)
    where = f"episode {episode.episode_index} {EXPERT_FRAME_KEY}"
    frame = frames_from_6d(episode[EXPERT_FRAME_KEY], name=where)
    wrench = np.asarray(episode[EXPERT_WRENCH_KEY], dtype=np.float64) * mask
    contact = mask.any(axis=1)
    mode = np.where(contact, int(InteractionMode.ANCHORING), int(InteractionMode.FREE))
    return labels_with_targets(frame, mask, wrench, contact, mode, np.ones(len(mask)), config, lead=lead)

"""Label-recovery settings: one frozen :class:`LabelConfig`, per-task presets, the interaction modes.

Thresholds follow notes/interaction-labels.md (Force Policy's per-task values for flipping and
charger insertion); the other tasks start from the same reasoning and are tuned against the sim
experts' ground truth (``fp2.labels.evaluate.evaluate_against_expert``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Literal

import numpy as np

from fp2.config import ConfigError


class InteractionMode(IntEnum):
    """One label per patch; the mask each mode implies is :func:`mode_masks` (default :data:`MODE_MASKS`)."""

    FREE = 0  # no contact: S = 0, Ŵ = 0
    SLIDING = 1  # moving along a surface: force on z only
    SCREWING = 2  # rotation about z, little translation: fz + tz
    PIVOTING = 3  # rotation about an axis off z (leverage): fx, fy, fz
    ANCHORING = 4  # pushing with little motion (pressing, insertion): all six axes


#: ``(5, 6)`` default selection mask per mode over ``[fx fy fz tx ty tz]`` in Σ (1 = force-controlled).
MODE_MASKS: np.ndarray = np.array(
    [
        [0, 0, 0, 0, 0, 0],
        [0, 0, 1, 0, 0, 0],
        [0, 0, 1, 0, 0, 1],
        [1, 1, 1, 0, 0, 0],
        [1, 1, 1, 1, 1, 1],
    ],
    dtype=np.float32,
)
MODE_MASKS.setflags(write=False)


@dataclass(frozen=True)
class LabelConfig:
    """How demonstrations at ``rate_hz`` are cut, tested for contact, framed, classified and smoothed.

    Attributes:
        rate_hz: sample rate the step counts below refer to (the dataset's fps must match).
        patch_steps: samples per patch (one frame + one mode each).
        force_threshold_n / torque_threshold_nm: a patch is in contact when ‖mean f‖ or ‖mean τ‖
            exceeds these.
        frame_speed_mps: tangential speed (orthogonal to the mean force) above which the frame is
            built motion-dominant (x from the twist) rather than force-dominant (z from the wrench).
        angular_weight_m: w in the stacked ``[v; w·ω]`` whose principal direction gives x.
        parallel_limit: |x·z| above which x falls back to a fixed TCP axis (x, else y).
        slide_speed_mps: ‖v_⊥‖ (velocity orthogonal to z) above which a contact patch slides.
        rotation_speed_radps: ‖ω‖ above which a contact patch rotates (screwing or pivoting).
        screw_alignment: |ω̂·z| above which a rotation is screwing, else pivoting.
        confidence_ratio: a statistic this many times above/below its threshold is fully confident.
        uncertain_confidence: runs whose mean confidence is below this are absorbed.
        min_run_patches / short_run_confidence: runs shorter than ``min_run_patches`` with mean
            confidence below ``short_run_confidence`` are absorbed too.
        frame_drift_deg: inside a run one Σ is kept until the contact normal drifts by more than
            this; then a new constant piece starts (0 = a frame per patch, 180 = one per run).
        remove_friction: in a motion-dominant frame keep x (the velocity, tangent to a fixed
            surface) exact and make z orthogonal to it, which removes the friction that tilts the
            mean force by up to atan μ; off, z is the mean-force direction (right when the surface
            itself recedes along its normal, e.g. a face that turns away while pushed).
        pivot_normal: when a contact group pivots (‖ω̄‖ ≥ ``rotation_speed_radps``, |ω̂·z| below
            ``screw_alignment``), make z orthogonal to the rotation axis ω̂: a face turning about an
            axis off its normal keeps that normal ⟂ ω̂, whereas static-friction drag on a pusher stuck
            to it tilts the mean force along ω̂ too (see :func:`fp2.labels.frames.estimate_frame`).
        refine_boundaries: move contact/free switches from patch edges to the first/last sample
            that passes the contact test.
        push_through_speed_mps: after a contact ends, steps in which the TCP keeps moving along that
            contact's z faster than this keep its label (the peg dropping into its bore, a plug running
            on past a detent: the operator is still pushing, into a void); 0 disables.
        lead_horizon_steps: the lead-the-switch horizon (steps at ``rate_hz``).
        wrench_lead_steps: Ŵ at a contact step is the wrench measured this many steps later in the same
            contact (the run's last step near its end). A step's observation is read *before* its command
            is sent, and in stiff contact the force loop settles within the step, so the wrench that
            step's command applied is the *next* sample's: with 1 the label is (nearly) the operator's
            command. With 0 the label is the very measurement π_F reads, which it can learn to copy back
            (a neutral loop that never starts a new push, e.g. Insert Peg's sideways push on the rim).
        release_fraction: a contact step's target is release once the contact fraction over the
            coming horizon falls below this.
        position_axes_wrench: Ŵ on position-controlled axes in contact: ``"measured"`` keeps the
            measured reaction wrench (what ``fp2.force_policy.loss`` expects there: a mispredicted S
            bit then holds the present force instead of yielding), ``"zero"`` zeroes them.
        pivot_zero_force: pivoting asks for zero force on x, y, z (compliance around the pivot).
        isotropic_tcp_frame: where S selects fx, fy, fz alike and tx, ty, tz alike (an insertion pushed
            with S = fx fy fz, all six, pivoting), no choice of Σ changes what the law does (its gains are
            the same on every axis of a block), so Σ is not identifiable from a demo: label it the TCP
            frame there and let Ŵ carry the measured wrench's direction (a rim slide's sideways push)
            instead of a per-patch frame π_F would have to learn to tilt step by step.
        sliding_mask / screwing_mask / pivoting_mask / anchoring_mask: S of each contact mode over
            ``[fx fy fz tx ty tz]`` (defaults: :data:`MODE_MASKS`, the note's convention); a task whose
            controller means e.g. "push on z, comply in x/y" while inserting sets its own.
    """

    rate_hz: float = 50.0
    patch_steps: int = 4
    force_threshold_n: float = 3.0
    torque_threshold_nm: float = 0.5
    frame_speed_mps: float = 0.02
    angular_weight_m: float = 0.05
    parallel_limit: float = 0.98
    slide_speed_mps: float = 0.02
    rotation_speed_radps: float = 0.2
    screw_alignment: float = 0.98
    confidence_ratio: float = 2.0
    uncertain_confidence: float = 0.15
    min_run_patches: int = 3
    short_run_confidence: float = 0.9
    frame_drift_deg: float = 5.0
    remove_friction: bool = True
    pivot_normal: bool = False
    refine_boundaries: bool = True
    push_through_speed_mps: float = 0.0
    lead_horizon_steps: int = 40
    wrench_lead_steps: int = 0
    release_fraction: float = 0.5
    position_axes_wrench: Literal["measured", "zero"] = "measured"
    pivot_zero_force: bool = True
    isotropic_tcp_frame: bool = False
    sliding_mask: tuple[int, ...] = (0, 0, 1, 0, 0, 0)
    screwing_mask: tuple[int, ...] = (0, 0, 1, 0, 0, 1)
    pivoting_mask: tuple[int, ...] = (1, 1, 1, 0, 0, 0)
    anchoring_mask: tuple[int, ...] = (1, 1, 1, 1, 1, 1)

    def __post_init__(self) -> None:
        positive = (
            "rate_hz",
            "force_threshold_n",
            "torque_threshold_nm",
            "frame_speed_mps",
            "slide_speed_mps",
            "rotation_speed_radps",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"LabelConfig.{name}: expected > 0, got {getattr(self, name)!r}")
        if self.patch_steps < 1:
            raise ConfigError(f"LabelConfig.patch_steps: expected ≥ 1, got {self.patch_steps}")
        if self.min_run_patches < 1:
            raise ConfigError(f"LabelConfig.min_run_patches: expected ≥ 1, got {self.min_run_patches}")
        if self.wrench_lead_steps < 0:
            raise ConfigError(f"LabelConfig.wrench_lead_steps: expected ≥ 0, got {self.wrench_lead_steps}")
        if self.lead_horizon_steps < 0:
            raise ConfigError(f"LabelConfig.lead_horizon_steps: expected ≥ 0, got {self.lead_horizon_steps}")
        if self.push_through_speed_mps < 0:
            got = self.push_through_speed_mps
            raise ConfigError(f"LabelConfig.push_through_speed_mps: expected ≥ 0 (0 = off), got {got!r}")
        if self.angular_weight_m < 0:
            raise ConfigError(f"LabelConfig.angular_weight_m: expected ≥ 0, got {self.angular_weight_m}")
        if not self.confidence_ratio > 1:
            raise ConfigError(f"LabelConfig.confidence_ratio: expected > 1, got {self.confidence_ratio}")
        for name in ("parallel_limit", "screw_alignment"):
            if not 0 < getattr(self, name) < 1:
                raise ConfigError(f"LabelConfig.{name}: expected in (0, 1), got {getattr(self, name)!r}")
        for name in ("uncertain_confidence", "short_run_confidence", "release_fraction"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"LabelConfig.{name}: expected in [0, 1], got {getattr(self, name)!r}")
        if not 0 <= self.frame_drift_deg <= 180:
            raise ConfigError(
                f"LabelConfig.frame_drift_deg: expected in [0, 180], got {self.frame_drift_deg}"
            )
        for name in ("sliding_mask", "screwing_mask", "pivoting_mask", "anchoring_mask"):
            bits = getattr(self, name)
            if len(bits) != 6 or any(b not in (0, 1) for b in bits) or not any(bits):
                raise ConfigError(
                    f"LabelConfig.{name}: expected 6 entries in {{0, 1}} with at least one force axis, "
                    f"got {bits!r}"
                )
        if self.position_axes_wrench not in ("measured", "zero"):
            raise ConfigError(
                "LabelConfig.position_axes_wrench: expected 'measured' or 'zero', "
                f"got {self.position_axes_wrench!r}"
            )


#: Presets for the four sim tasks in ``fp2_plugins.mujoco`` (keys are the registered task names).
#: Start: the note's thresholds. Then tuned on each task's scripted expert (``evaluate_against_expert``):
#: the sim F/T reads ~0 N off contact, so contact thresholds sit just above the experts' own touch
#: thresholds, and each task's masks follow what its expert commands in each mode (none of them
#: force-controls a torque axis).
_PUSH_Z = (0, 0, 1, 0, 0, 0)
_PUSH_XYZ = (1, 1, 1, 0, 0, 0)
TASK_LABEL_CONFIGS: dict[str, LabelConfig] = {
    # Pushing a box face round a pivot: S = fz throughout; the face turns away while pushed, so the
    # velocity is not tangent to it and friction removal would tilt z. The pusher sticks to the face,
    # and 1-2 N of stiction drag tilts the mean force 10-14° off the normal: pivot_normal removes the
    # drag along the rotation axis (the face normal is ⟂ ω̂), and since the drag fluctuates patch to
    # patch while the normal turns < 20° in the TCP frame over a push, one Σ per push run (drift 30°)
    # averages the rest (median on seeds 778-782: 13.5° → 8.9°). The push *is* the flip: Ŵ keeps the
    # measured push on the pivoting patches (77 % of contact steps) instead of the default zero force,
    # which taught π_F "fz selected, 0 N" for the whole push (expert vs recovered |ΔF| median 3.1 → 1.2 N).
    "flip_box": LabelConfig(
        force_threshold_n=1.0,
        pivot_normal=True,
        pivot_zero_force=False,
        frame_drift_deg=30.0,
        torque_threshold_nm=0.5,
        slide_speed_mps=0.02,
        rotation_speed_radps=0.2,
        screw_alignment=0.98,
        remove_friction=False,
        anchoring_mask=_PUSH_Z,
        pivoting_mask=_PUSH_Z,
    ),
    # Plug along the socket axis, compliant sideways (S = fx, fy, fz). The sleeve resists with only
    # 6-9 N, so Force Policy's 10 N threshold would miss it; the plug runs on past the detent.
    "insert_ev_charger": LabelConfig(
        force_threshold_n=3.0,
        torque_threshold_nm=2.0,
        slide_speed_mps=0.02,
        rotation_speed_radps=0.25,
        screw_alignment=0.8,
        push_through_speed_mps=0.01,
        anchoring_mask=_PUSH_XYZ,
    ),
    # Tight peg: pressed with S = fx, fy, fz, slid on the rim with S = fz; it drops into the bore
    # after a 2-6 N touch (push-through), so the contact threshold is low. (isotropic_tcp_frame and
    # wrench_lead_steps were measured here and did not help π_F: docs/results.md.)
    "insert_peg": LabelConfig(
        force_threshold_n=2.0,
        torque_threshold_nm=1.0,
        slide_speed_mps=0.02,
        rotation_speed_radps=0.25,
        screw_alignment=0.9,
        push_through_speed_mps=0.01,
        anchoring_mask=_PUSH_XYZ,
    ),
    # Wiping: the tool turns with the surface (ω ≈ v / r), which must not read as pivoting; a press
    # before the stroke starts is a surface contact (push on z), not an insertion.
    "wipe_curve": LabelConfig(
        force_threshold_n=3.0,
        torque_threshold_nm=1.0,
        slide_speed_mps=0.015,
        rotation_speed_radps=0.6,
        screw_alignment=0.98,
        anchoring_mask=_PUSH_Z,
    ),
}


def mode_masks(config: LabelConfig) -> np.ndarray:
    """``(5, 6)`` float32 S per :class:`InteractionMode` under ``config`` (free space is all zero)."""
    rows = [(0,) * 6, config.sliding_mask, config.screwing_mask, config.pivoting_mask, config.anchoring_mask]
    return np.array(rows, dtype=np.float32)


def label_config_for(task: str, *, default: LabelConfig | None = None) -> LabelConfig:
    """The preset for ``task``: a key of :data:`TASK_LABEL_CONFIGS`, else the ``label_config`` a task plugin
    registered for it (``k=v`` overrides of :class:`LabelConfig`); ``default`` (or an error listing the
    known presets) when neither has one."""
    if task in TASK_LABEL_CONFIGS:
        return TASK_LABEL_CONFIGS[task]
    from fp2.config import apply_overrides
    from fp2.plugins import get_plugin_manager

    registered = get_plugin_manager().registry()["task"]
    found = registered.get(task)
    if found is not None and found.spec.label_config is not None:
        try:
            return apply_overrides(LabelConfig(), found.spec.label_config)
        except ConfigError as e:
            raise ConfigError(f"label_config of task plugin {found.plugin!r} ({task}): {e}") from None
    if default is not None:
        return default
    plugins = [n for n, r in registered.items() if r.spec.label_config is not None]
    known = sorted({*TASK_LABEL_CONFIGS, *plugins})
    raise ConfigError(f"no label config for task {task!r}; known: {known}")

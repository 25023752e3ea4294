"""Agreement of recovered labels with a sim expert's ground truth (``expert.mask`` / ``expert.frame``).

Definitions (labels compared *before* lead-the-switch; a step "has a force axis" when any of its
six S entries is 1, read as > 0.5):

- ``mask_agreement``: among steps where the expert's S or the recovered S has a force axis, the
  fraction whose six entries all match. Steps where both say free space do not count, so a demo
  that is mostly free motion cannot score high by recovering free space.
- ``normal_angle_deg_median``: the median angle (degrees) between the recovered and the expert's
  Σ z axis (the contact normal) over the expert's contact steps (expert S has a force axis).
- ``force_error_n_median`` (when the episodes carry ``expert.wrench``): the median, over the expert's
  contact steps, of |f_expert − f_recovered| (N), each the force Ŵ asks for on its own force axes
  (S-masked Ŵ, rotated from its Σ to the TCP frame) — what π_F would be taught to push with. A mask
  and a normal can agree while Ŵ is wrong (zeroed, or the measured force where the world yields).

Either is NaN when no step counts. Over several episodes the steps are pooled, not averaged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fp2.datasets.features import TWIST_KEY, WRENCH_KEY
from fp2.datasets.reader import EpisodeArrays
from fp2.labels.config import LabelConfig
from fp2.labels.frames import frames_from_6d
from fp2.labels.recover import LabelError, RecoveredLabels, recover_labels

EXPERT_MASK_KEY = "expert.mask"
EXPERT_FRAME_KEY = "expert.frame"
EXPERT_WRENCH_KEY = "expert.wrench"
STATE_KEY = "observation.state"


@dataclass(frozen=True)
class _Counts:
    matches: int
    mask_steps: int
    normal_angles_deg: np.ndarray
    force_errors_n: np.ndarray  # empty without the expert's wrench


def _selected_force_tcp(frame: np.ndarray, mask: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """``(T, 3)`` the force Ŵ asks for on its force axes, rotated from Σ ``(T, 3, 3)`` to the TCP frame."""
    return np.einsum("tij,tj->ti", frame, np.asarray(wrench)[:, :3] * (np.asarray(mask)[:, :3] > 0.5))


def _counts(
    recovered: RecoveredLabels,
    expert_mask: np.ndarray,
    expert_frame_6d: np.ndarray,
    expert_wrench: np.ndarray | None = None,
) -> _Counts:
    n = len(recovered)
    exp_mask = np.asarray(expert_mask, dtype=np.float64)
    exp_frame = np.asarray(expert_frame_6d, dtype=np.float64)
    if exp_mask.shape != (n, 6):
        raise LabelError(
            f"expert_mask: expected shape ({n}, 6) to match the recovered labels, got {exp_mask.shape}"
        )
    if exp_frame.shape != (n, 6):
        raise LabelError(
            f"expert_frame_6d: expected shape ({n}, 6) to match the recovered labels, got {exp_frame.shape}"
        )
    exp_wrench = None if expert_wrench is None else np.asarray(expert_wrench, dtype=np.float64)
    if exp_wrench is not None and exp_wrench.shape != (n, 6):
        raise LabelError(
            f"expert_wrench: expected shape ({n}, 6) to match the recovered labels, got {exp_wrench.shape}"
        )
    exp_bits = exp_mask > 0.5
    rec_bits = np.asarray(recovered.mask_pre_lead) > 0.5
    counted = exp_bits.any(axis=1) | rec_bits.any(axis=1)
    matches = int(np.all(exp_bits == rec_bits, axis=1)[counted].sum())
    expert_contact = exp_bits.any(axis=1)
    angles, force_errors = np.zeros(0), np.zeros(0)
    if expert_contact.any():
        frame_true = frames_from_6d(exp_frame[expert_contact], name="expert_frame_6d")
        frame_rec = np.asarray(recovered.frame_pre_lead)[expert_contact]
        z_true, z_rec = frame_true[:, :, 2], frame_rec[:, :, 2]
        cos = np.sum(z_true * z_rec, axis=1)
        sin = np.linalg.norm(np.cross(z_true, z_rec), axis=1)
        angles = np.degrees(np.arctan2(sin, cos))
        if exp_wrench is not None:
            f_true = _selected_force_tcp(frame_true, exp_mask[expert_contact], exp_wrench[expert_contact])
            f_rec = _selected_force_tcp(
                frame_rec,
                np.asarray(recovered.mask_pre_lead)[expert_contact],
                np.asarray(recovered.wrench_pre_lead)[expert_contact],
            )
            force_errors = np.linalg.norm(f_true - f_rec, axis=1)
    return _Counts(matches, int(counted.sum()), angles, force_errors)


def _summary(counts: list[_Counts]) -> dict[str, float]:
    matches = sum(c.matches for c in counts)
    mask_steps = sum(c.mask_steps for c in counts)
    angles = np.concatenate([c.normal_angles_deg for c in counts]) if counts else np.zeros(0)
    out = {
        "mask_agreement": matches / mask_steps if mask_steps else float("nan"),
        "normal_angle_deg_median": float(np.median(angles)) if angles.size else float("nan"),
    }
    errors = np.concatenate([c.force_errors_n for c in counts]) if counts else np.zeros(0)
    if errors.size:
        out["force_error_n_median"] = float(np.median(errors))
    return out


def label_agreement(
    recovered: RecoveredLabels,
    expert_mask: np.ndarray,
    expert_frame_6d: np.ndarray,
    expert_wrench: np.ndarray | None = None,
) -> dict[str, float]:
    """``{"mask_agreement", "normal_angle_deg_median"}`` of one episode (see the module docstring), and
    ``"force_error_n_median"`` when ``expert_wrench`` is given.

    Args:
        recovered: labels of T steps (their pre-lead mask, frame and wrench are compared).
        expert_mask: ``(T, 6)`` the expert's S.
        expert_frame_6d: ``(T, 6)`` the expert's Σ (first two columns, relative to the TCP).
        expert_wrench: ``(T, 6)`` the expert's Ŵ in its Σ, or None.
    """
    return _summary([_counts(recovered, expert_mask, expert_frame_6d, expert_wrench)])


def recover_episode(episode: EpisodeArrays, config: LabelConfig, *, lead: bool = True) -> RecoveredLabels:
    """Labels of one dataset episode: its state, wrench and twist (differentiated when absent)."""
    if abs(episode.fps - config.rate_hz) > 1e-6:
        raise LabelError(
            f"episode {episode.episode_index}: recorded at {episode.fps} Hz but the label config is for "
            f"{config.rate_hz} Hz; set rate_hz (and the step counts patch_steps, lead_horizon_steps) to match"
        )
    twist = episode.arrays.get(TWIST_KEY)
    try:
        return recover_labels(episode[STATE_KEY], twist, episode[WRENCH_KEY], config, lead=lead)
    except LabelError as err:
        raise LabelError(f"episode {episode.episode_index}: {err}") from err


def evaluate_against_expert(episodes: list[EpisodeArrays], config: LabelConfig) -> dict[str, float]:
    """Recover labels for each expert episode and score them against ``expert.mask`` / ``expert.frame``.

    Returns ``{"mask_agreement", "normal_angle_deg_median", "steps", "mask_steps", "contact_steps",
    "episodes"}``: the pooled metrics, all steps, the steps counted by each metric, episodes; plus for
    each metric ``<key>_se`` (standard error of the per-episode values) and ``<key>_min_episode`` (the worst
    episode: lowest agreement, largest median angle or force error). ``force_error_n_median`` (with its
    ``_se`` and ``_min_episode``) is added when every episode carries ``expert.wrench``.
    """
    if not episodes:
        raise LabelError("evaluate_against_expert: no episodes given")
    with_wrench = all(EXPERT_WRENCH_KEY in ep.arrays for ep in episodes)
    counts = []
    for ep in episodes:
        rec = recover_episode(ep, config, lead=False)
        wrench = ep[EXPERT_WRENCH_KEY] if with_wrench else None
        counts.append(_counts(rec, ep[EXPERT_MASK_KEY], ep[EXPERT_FRAME_KEY], wrench))
    out: dict[str, float] = dict(_summary(counts))
    # The spread over episodes (standard errors of the per-episode values), so a threshold on the pooled
    # figure can keep a known margin: sim contact outcomes differ slightly between CPUs.
    per_ep = [_summary([c]) for c in counts]
    for key in ("mask_agreement", "normal_angle_deg_median", "force_error_n_median"):
        if key not in out:
            continue
        values = np.array([p.get(key, np.nan) for p in per_ep], dtype=np.float64)
        values = values[np.isfinite(values)]
        out[f"{key}_se"] = (
            float(values.std(ddof=1) / np.sqrt(len(values))) if len(values) > 1 else float("nan")
        )
        out[f"{key}_min_episode"] = (
            float(values.min() if key == "mask_agreement" else values.max()) if len(values) else float("nan")
        )
    out["steps"] = sum(ep.length for ep in episodes)
    out["mask_steps"] = sum(c.mask_steps for c in counts)
    out["contact_steps"] = sum(len(c.normal_angles_deg) for c in counts)
    out["episodes"] = len(episodes)
    return out

"""Recover (Σ, S, Ŵ) per step from one demonstration's TCP pose, twist and wrench.

Pipeline (notes/interaction-labels.md): patches → contact test → per-patch frame → mode and
confidence → smoothing of weak runs → per-step labels with contact switches refined to the sample →
one Σ per constant piece of each run → mask and Ŵ in Σ → lead the switch. Optionally, before
smoothing, contacts that run on into a void keep their label (:mod:`fp2.labels.push_through`).

Ŵ is the measured wrench expressed in Σ (``[Rᵀ f, Rᵀ τ]``). Free space has Ŵ = 0. On
position-controlled axes in contact, ``config.position_axes_wrench`` decides: ``"measured"``
(default) keeps the measured reaction there — the force-policy loss weights those axes low but
expects a sane value, and a wrongly predicted S bit then holds today's force instead of letting go;
``"zero"`` zeroes them. Pivoting asks for zero force on its force axes when ``config.pivot_zero_force``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fp2.errors import FP2Error
from fp2.labels.config import InteractionMode, LabelConfig
from fp2.labels.frames import (
    contact_normal,
    estimate_frame,
    frames_to_6d,
    orthonormal_frame,
    project_off_pivot_axis,
)
from fp2.labels.lead import lead_the_switch
from fp2.labels.modes import classify_patches, masks_of
from fp2.labels.patches import measure_patches, patch_bounds
from fp2.labels.push_through import push_through_patches
from fp2.labels.smoothing import runs_of, smooth_patch_modes
from fp2.labels.twist import twist_from_pose

_NEVER = np.iinfo(np.int64).max


class LabelError(FP2Error, ValueError):
    """Inputs to label recovery (or stored labels) are malformed; the message names what and why."""


@dataclass(frozen=True)
class RecoveredLabels:
    """Labels of one episode of T steps. Σ is relative to the TCP frame (columns x, y, z).

    ``frame`` / ``frame_6d`` / ``mask`` / ``wrench`` are the training targets (after lead-the-switch
    when ``lead``); the ``*_pre_lead`` fields, ``contact`` and ``mode`` describe what the demo did
    at each step and are what agreement with ground truth is measured on.

    Attributes:
        frame: ``(T, 3, 3)``; frame_6d: ``(T, 6)`` its first two columns.
        mask: ``(T, 6)`` S in {0, 1} over ``[fx fy fz tx ty tz]`` in Σ.
        wrench: ``(T, 6)`` Ŵ in Σ, robot-on-environment, N / Nm.
        contact: ``(T,)`` bool; mode: ``(T,)`` :class:`InteractionMode` codes.
        confidence: ``(T,)`` the (smoothed) confidence of each step's patch, in [0, 1].
    """

    frame: np.ndarray
    frame_6d: np.ndarray
    mask: np.ndarray
    wrench: np.ndarray
    contact: np.ndarray
    mode: np.ndarray
    confidence: np.ndarray
    frame_pre_lead: np.ndarray
    frame_6d_pre_lead: np.ndarray
    mask_pre_lead: np.ndarray
    wrench_pre_lead: np.ndarray
    lead: bool

    def __len__(self) -> int:
        return len(self.mode)


def _as_series(name: str, value: np.ndarray, width: int, expected: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != width or arr.shape[0] < 1:
        raise LabelError(f"{name}: expected shape (T, {width}) {expected} with T ≥ 1, got {arr.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
    if bad.size:
        raise LabelError(f"{name}: NaN/Inf at {bad.size} step(s), first at step {bad[0]}")
    return arr


def _refine_contact_switches(
    step_mode: np.ndarray,
    patch_mode: np.ndarray,
    pushed: np.ndarray,
    bounds: np.ndarray,
    wrench: np.ndarray,
    config: LabelConfig,
) -> np.ndarray:
    """Move each free↔contact switch inside its two patches to where the per-sample test agrees best.

    Switches out of a pushed-through patch stay put: nothing is measured there to refine with.
    """
    free = int(InteractionMode.FREE)
    step_contact = (np.linalg.norm(wrench[:, :3], axis=1) > config.force_threshold_n) | (
        np.linalg.norm(wrench[:, 3:], axis=1) > config.torque_threshold_nm
    )
    out = step_mode.copy()
    prev = 0
    for k in range(len(patch_mode) - 1):
        left, right = int(patch_mode[k]), int(patch_mode[k + 1])
        if (left == free) == (right == free) or pushed[k] or pushed[k + 1]:
            continue
        lo, hi, edge = max(int(bounds[k, 0]), prev), int(bounds[k + 1, 1]), int(bounds[k + 1, 0])
        c = step_contact[lo:hi]
        want_left = left != free  # the contact test's value expected left of the switch
        cuts = np.arange(len(c) + 1)
        before = np.concatenate([[0], np.cumsum(c != want_left)])
        after = np.concatenate([[0], np.cumsum((c == want_left)[::-1])])[::-1]
        cost = (before + after).astype(np.int64)
        # The contact side keeps its passing samples (or at least one step): a refinement never
        # erases a contact that the patch test (or a touch) found.
        if want_left:
            hits = np.flatnonzero(step_contact[lo:edge])
            cost[: int(hits[-1]) + 1 if hits.size else 1] = _NEVER
        else:
            hits = np.flatnonzero(step_contact[edge:hi])
            cost[(edge - lo + int(hits[0]) if hits.size else len(c) - 1) + 1 :] = _NEVER
        best = cuts[cost == cost.min()]
        b = lo + int(best[np.argmin(np.abs(lo + best - edge))])
        out[lo:b], out[b:hi] = left, right
        prev = b
    return out


def _chunk_normal(twist: np.ndarray, wrench: np.ndarray, a: int, b: int, config: LabelConfig) -> np.ndarray:
    """Unit contact normal of samples ``[a, b)`` for the drift test: the mean-force direction, made
    orthogonal to a pivot axis under ``config.pivot_normal`` (so drag along that axis starts no piece)."""
    z = contact_normal(wrench[a:b, :3], wrench[a:b, 3:], config)
    if config.pivot_normal and np.any(z):
        projected = project_off_pivot_axis(z, twist[a:b, 3:], config)
        if projected is not None:
            return projected
    return z


def _piece_frames(twist: np.ndarray, wrench: np.ndarray, a: int, b: int, config: LabelConfig) -> np.ndarray:
    """``(b − a, 3, 3)``: one Σ per piece of the run ``[a, b)`` whose normal stays within the drift limit."""
    chunks = patch_bounds(b - a, config.patch_steps) + a
    cos_limit = np.cos(np.deg2rad(config.frame_drift_deg))
    pieces: list[list[int]] = [[int(chunks[0, 0]), int(chunks[0, 1])]]
    z_sum = _chunk_normal(twist, wrench, int(chunks[0, 0]), int(chunks[0, 1]), config)
    for c0, c1 in chunks[1:]:
        z = _chunk_normal(twist, wrench, int(c0), int(c1), config)
        n = float(np.linalg.norm(z_sum))
        if n > 1e-12 and np.any(z) and float(z @ z_sum) / n < cos_limit - 1e-12:
            pieces.append([int(c0), int(c1)])
            z_sum = z
        else:
            pieces[-1][1] = int(c1)
            z_sum = z_sum + z
    out = np.zeros((b - a, 3, 3))
    x_prev: np.ndarray | None = None
    for p0, p1 in pieces:
        est = estimate_frame(
            wrench[p0:p1, :3], wrench[p0:p1, 3:], twist[p0:p1, :3], twist[p0:p1, 3:], config, x_prev=x_prev
        )
        out[p0 - a : p1 - a] = est.rot
        x_prev = est.rot[:, 0]
    return out


def _hold_pushed_wrench(
    wrench_sigma: np.ndarray, contact: np.ndarray, pushed: np.ndarray, patch_steps: int
) -> None:
    """Pushed-through steps get (in place) a held Ŵ: the median over the first two patches of the
    contact the push runs into (what the operator's push measures once something resists), else over
    the last two patches of the contact it came from."""
    n = len(pushed)
    for a, b in runs_of(pushed):
        if not pushed[a]:
            continue
        hi = b
        while hi < min(n, b + 2 * patch_steps) and contact[hi] and not pushed[hi]:
            hi += 1
        lo = a
        while lo > max(0, a - 2 * patch_steps) and contact[lo - 1] and not pushed[lo - 1]:
            lo -= 1
        source = wrench_sigma[b:hi] if hi > b else wrench_sigma[lo:a]
        if len(source):
            wrench_sigma[a:b] = np.median(source, axis=0)


def _applied_wrench(wrench: np.ndarray, contact: np.ndarray, lead: int) -> np.ndarray:
    """``(T, 6)``: per contact step, the wrench measured ``lead`` steps later in the same contact run
    (clipped at the run's last step): what the step's command applied (see ``wrench_lead_steps``)."""
    if lead <= 0:
        return wrench
    index = np.arange(len(wrench))
    for a, b in runs_of(contact):
        if contact[a]:
            index[a:b] = np.minimum(index[a:b] + lead, b - 1)
    return wrench[index]


def _push_frame(before: np.ndarray, vel: np.ndarray, config: LabelConfig) -> np.ndarray:
    """Σ of a push-through: z along the mean velocity (in force mode against nothing, the TCP moves
    along the commanded push), x as close to the previous Σ's x as possible."""
    v_mean = vel.mean(axis=0)
    if float(v_mean @ before[:, 2]) <= 0:
        return before
    return orthonormal_frame(v_mean, before[:, 0], config.parallel_limit)


def recover_labels(
    pose: np.ndarray,
    twist: np.ndarray | None,
    wrench: np.ndarray,
    config: LabelConfig,
    *,
    lead: bool = True,
) -> RecoveredLabels:
    """Labels of one demonstration sampled at ``config.rate_hz``.

    Args:
        pose: ``(T, 8)`` TCP pose + gripper ``(x, y, z, qw, qx, qy, qz, g)`` in the base frame.
        twist: ``(T, 6)`` TCP twist ``(v m/s, ω rad/s)`` in the TCP frame, or None to differentiate
            ``pose`` (:func:`fp2.labels.twist.twist_from_pose`).
        wrench: ``(T, 6)`` robot-on-environment wrench about the TCP, TCP frame, N / Nm.
        config: thresholds (see :data:`fp2.labels.config.TASK_LABEL_CONFIGS`).
        lead: shift the targets to anticipate contact switches (the ``*_pre_lead`` fields never are).
    """
    pose_arr = _as_series("pose", pose, 8, "(x, y, z, qw, qx, qy, qz, gripper)")
    wrench_arr = _as_series("wrench", wrench, 6, "(fx, fy, fz, tx, ty, tz)")
    if twist is None:
        twist_arr = twist_from_pose(pose_arr, 1.0 / config.rate_hz)
    else:
        twist_arr = _as_series("twist", twist, 6, "(vx, vy, vz, wx, wy, wz)")
    lengths = {"pose": len(pose_arr), "twist": len(twist_arr), "wrench": len(wrench_arr)}
    if len(set(lengths.values())) != 1:
        raise LabelError(f"pose, twist and wrench must have the same number of steps, got {lengths}")
    n = len(wrench_arr)

    stats = measure_patches(twist_arr, wrench_arr, config)
    patch_mode, patch_conf = classify_patches(stats, config)
    sizes = stats.bounds[:, 1] - stats.bounds[:, 0]
    patch_mode, patch_conf, normals, pushed_patch = push_through_patches(
        patch_mode, patch_conf, stats.frame[:, :, 2], stats, config
    )
    patch_mode, patch_conf = smooth_patch_modes(patch_mode, patch_conf, normals, sizes, config)
    pushed_patch &= patch_mode != InteractionMode.FREE
    mode = np.repeat(patch_mode, sizes)
    confidence = np.repeat(patch_conf, sizes)
    if config.refine_boundaries:
        mode = _refine_contact_switches(mode, patch_mode, pushed_patch, stats.bounds, wrench_arr, config)
    contact = mode != InteractionMode.FREE
    pushed = np.repeat(pushed_patch, sizes) & contact

    frame = np.tile(np.eye(3), (n, 1, 1))
    measured = np.where(pushed, -1, mode)  # pushed-through steps have no force to frame with
    for a, b in runs_of(measured):
        if contact[a] and not pushed[a]:
            frame[a:b] = _piece_frames(twist_arr, wrench_arr, a, b, config)
    for a, b in runs_of(pushed):
        if pushed[a] and a > 0:
            frame[a:b] = _push_frame(frame[a - 1], twist_arr[a:b, :3], config)
    mask = masks_of(mode, config)
    if config.isotropic_tcp_frame:
        isotropic = (mask[:, :3] == mask[:, :1]).all(axis=1) & (mask[:, 3:] == mask[:, 3:4]).all(axis=1)
        frame[contact & isotropic] = np.eye(3)
    rot_t = np.swapaxes(frame, -1, -2)
    applied = _applied_wrench(wrench_arr, contact, config.wrench_lead_steps)
    wrench_sigma = np.concatenate(
        [
            np.einsum("tij,tj->ti", rot_t, applied[:, :3]),
            np.einsum("tij,tj->ti", rot_t, applied[:, 3:]),
        ],
        axis=1,
    )
    if config.position_axes_wrench == "zero":
        wrench_sigma = wrench_sigma * mask
    if config.pivot_zero_force:
        pivot = mode == InteractionMode.PIVOTING
        wrench_sigma[pivot, :3] *= 1.0 - np.asarray(config.pivoting_mask[:3], dtype=np.float64)
    wrench_sigma[~contact] = 0.0
    _hold_pushed_wrench(wrench_sigma, contact, pushed, config.patch_steps)

    return labels_with_targets(frame, mask, wrench_sigma, contact, mode, confidence, config, lead=lead)


def labels_with_targets(
    frame: np.ndarray,
    mask: np.ndarray,
    wrench: np.ndarray,
    contact: np.ndarray,
    mode: np.ndarray,
    confidence: np.ndarray,
    config: LabelConfig,
    *,
    lead: bool,
) -> RecoveredLabels:
    """:class:`RecoveredLabels` of what a demo did per step (``frame (T, 3, 3)``, ``mask``, ``wrench``
    ``(T, 6)``, ``contact``, ``mode``, ``confidence``), with training targets lead-shifted when ``lead``."""
    if lead:
        frame_t, mask_t, wrench_t = lead_the_switch(
            contact,
            frame,
            mask,
            wrench,
            horizon=config.lead_horizon_steps,
            release_fraction=config.release_fraction,
        )
    else:
        frame_t, mask_t, wrench_t = frame.copy(), mask.copy(), wrench.copy()
    return RecoveredLabels(
        frame=frame_t,
        frame_6d=frames_to_6d(frame_t),
        mask=mask_t,
        wrench=wrench_t,
        contact=contact,
        mode=mode,
        confidence=confidence,
        frame_pre_lead=frame,
        frame_6d_pre_lead=frames_to_6d(frame),
        mask_pre_lead=mask,
        wrench_pre_lead=wrench,
        lead=lead,
    )

"""Label recovery (Σ, S, Ŵ) on synthetic demonstrations with known ground truth."""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

from fp2.config import ConfigError, apply_overrides
from fp2.control.frames import rot6d_to_mat
from fp2.datasets import DemoWriter, EpisodeArrays, demo_features, load_episode_arrays
from fp2.labels import (
    MODE_MASKS,
    TASK_LABEL_CONFIGS,
    InteractionMode,
    LabelConfig,
    LabelError,
    RecoveredLabels,
    evaluate_against_expert,
    frames_from_6d,
    frames_to_6d,
    label_agreement,
    label_dataset,
    labels_dir,
    load_labels,
    mode_masks,
    recover_labels,
    twist_from_pose,
)
from fp2.labels.frames import estimate_frame, orthonormal_frame
from fp2.labels.twist import quat_wxyz_to_matrix

M = InteractionMode
DT = 0.02


@dataclass(frozen=True)
class Seg:
    """A stretch of a synthetic demo; wrench and twist are constant in the TCP frame."""

    steps: int
    mode: InteractionMode = M.FREE
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    omega: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Demo:
    pose: np.ndarray
    twist: np.ndarray
    wrench: np.ndarray
    mode: np.ndarray
    normal: np.ndarray  # (T, 3) true contact normal (unit force direction), zero in free space


def _exp_so3(w: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    k = w / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx


def _quat(r: np.ndarray) -> np.ndarray:
    from fp2.control.frames import mat_to_quat

    return mat_to_quat(r)


def synth(segs: list[Seg], *, seed: int = 0, noise: bool = True) -> Demo:
    """Piecewise-constant TCP-frame wrench/twist, a first-order low-pass on the wrench (like the
    sim's sensor filter), Gaussian noise, and the pose integrated from the twist."""
    rng = np.random.default_rng(seed)
    wrench = np.concatenate([np.tile(np.r_[s.force, s.torque], (s.steps, 1)) for s in segs])
    twist = np.concatenate([np.tile(np.r_[s.vel, s.omega], (s.steps, 1)) for s in segs])
    mode = np.concatenate([np.full(s.steps, int(s.mode)) for s in segs])
    normal = np.concatenate(
        [np.tile(np.asarray(s.force) / max(np.linalg.norm(s.force), 1e-12), (s.steps, 1)) for s in segs]
    )
    normal[mode == M.FREE] = 0.0
    filtered = np.zeros_like(wrench)
    for t in range(len(wrench)):
        filtered[t] = wrench[t] if t == 0 else filtered[t - 1] + 0.5 * (wrench[t] - filtered[t - 1])
    wrench = filtered
    if noise:
        wrench = wrench + rng.normal(size=wrench.shape) * np.r_[[0.3] * 3, [0.02] * 3]
        twist = twist + rng.normal(size=twist.shape) * np.r_[[0.002] * 3, [0.01] * 3]
    pose = np.zeros((len(twist), 8))
    p, r = np.zeros(3), np.eye(3)
    for t in range(len(twist)):
        pose[t, :3], pose[t, 3:7], pose[t, 7] = p, _quat(r), 1.0
        p = p + r @ twist[t, :3] * DT
        r = r @ _exp_so3(twist[t, 3:] * DT)
    return Demo(pose, twist, wrench, mode, normal)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


def _interior(mode: np.ndarray, margin: int = 6) -> np.ndarray:
    """Steps at least ``margin`` away from any change of the true mode."""
    change = np.flatnonzero(mode[1:] != mode[:-1]) + 1
    keep = np.ones(len(mode), dtype=bool)
    for c in change:
        keep[max(0, c - margin) : c + margin] = False
    return keep


def _check_frames(frame: np.ndarray) -> None:
    eye = np.broadcast_to(np.eye(3), frame.shape)
    np.testing.assert_allclose(np.swapaxes(frame, -1, -2) @ frame, eye, atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(frame), 1.0, atol=1e-9)


PUSH_DIR = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
SLIDE_DIR = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
SCENARIOS = {
    "anchoring": [Seg(60, vel=(0.0, 0.0, 0.05)), Seg(80, M.ANCHORING, force=tuple(15.0 * PUSH_DIR)), Seg(40)],
    "sliding": [
        Seg(40, vel=(0.0, 0.0, 0.04)),
        Seg(100, M.SLIDING, force=(0.0, 0.0, 10.0), vel=tuple(0.05 * SLIDE_DIR)),
        Seg(40, vel=(0.0, 0.0, -0.04)),
    ],
    "screwing": [
        Seg(40),
        Seg(80, M.SCREWING, force=(0.0, 0.0, 6.0), torque=(0.0, 0.0, 0.8), omega=(0, 0, 1.0)),
    ],
    "pivoting": [
        Seg(40),
        Seg(80, M.PIVOTING, force=(0.0, 0.0, 8.0), vel=(0.0, 0.005, 0.0), omega=(0.8, 0.0, 0.0)),
        Seg(40),
    ],
}
CONFIG = LabelConfig(force_threshold_n=3.0, torque_threshold_nm=0.5, lead_horizon_steps=20)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_modes_masks_and_normals_match_the_ground_truth(name: str) -> None:
    demo = synth(SCENARIOS[name], seed=1)
    rec = recover_labels(demo.pose, demo.twist, demo.wrench, CONFIG)
    keep = _interior(demo.mode)
    np.testing.assert_array_equal(rec.mode[keep], demo.mode[keep])
    np.testing.assert_array_equal(rec.mask_pre_lead[keep], MODE_MASKS[demo.mode[keep]])
    np.testing.assert_array_equal(rec.contact, rec.mode != M.FREE)
    contact = keep & (demo.mode != M.FREE)
    assert np.median(_angle_deg(rec.frame_pre_lead[contact, :, 2], demo.normal[contact])) < 3.0
    _check_frames(rec.frame)
    _check_frames(rec.frame_pre_lead)
    np.testing.assert_allclose(frames_from_6d(rec.frame_6d), rec.frame, atol=1e-9)
    # Free space: S = 0, Ŵ = 0, Σ = the TCP frame.
    free = rec.mode == M.FREE
    assert not rec.mask_pre_lead[free].any() and not rec.wrench_pre_lead[free].any()
    np.testing.assert_array_equal(
        rec.frame_pre_lead[free], np.broadcast_to(np.eye(3), (int(free.sum()), 3, 3))
    )


def test_sliding_frame_has_z_on_the_normal_and_x_along_the_motion() -> None:
    demo = synth(SCENARIOS["sliding"], seed=2)
    rec = recover_labels(demo.pose, demo.twist, demo.wrench, CONFIG)
    sliding = _interior(demo.mode) & (demo.mode == M.SLIDING)
    assert np.max(_angle_deg(rec.frame_pre_lead[sliding, :, 2], np.array([0.0, 0.0, 1.0]))) < 3.0
    assert np.max(_angle_deg(rec.frame_pre_lead[sliding, :, 0], SLIDE_DIR)) < 5.0
    # Ŵ is the measured wrench in Σ: the normal force lands on z, the force axis of a sliding mask.
    assert np.all(np.abs(rec.wrench_pre_lead[sliding, 2] - 10.0) < 1.5)


def test_friction_does_not_tilt_the_sliding_normal() -> None:
    # μ = 0.5: the mean force leans 27° back from the normal; z must still be the normal.
    force = 10.0 * np.array([0.0, 0.0, 1.0]) + 5.0 * SLIDE_DIR
    slide = Seg(100, M.SLIDING, force=tuple(force), vel=tuple(-0.05 * SLIDE_DIR))
    demo = synth([Seg(30), slide, Seg(30)], seed=12)
    rec = recover_labels(demo.pose, demo.twist, demo.wrench, CONFIG)
    sliding = _interior(demo.mode) & (demo.mode == M.SLIDING)
    assert (rec.mode[sliding] == M.SLIDING).all()
    assert np.median(_angle_deg(rec.frame_pre_lead[sliding, :, 2], np.array([0.0, 0.0, 1.0]))) < 2.0
    # Off (for surfaces that recede while pushed), z is the mean force, friction included.
    leaning = recover_labels(demo.pose, demo.twist, demo.wrench, replace(CONFIG, remove_friction=False))
    tilt = np.median(_angle_deg(leaning.frame_pre_lead[sliding, :, 2], np.array([0.0, 0.0, 1.0])))
    assert tilt == pytest.approx(np.degrees(np.arctan(0.5)), abs=2.0)


def test_push_through_keeps_a_contact_that_runs_on_into_a_void() -> None:
    """A peg brushes the chamfer (two samples of 5 N, diluted by the patch mean), drops into the
    bore at the search speed with nothing resisting, and seats; a lone bump without motion stays free."""
    segs = [
        Seg(40, vel=(0.0, 0.0, 0.015)),
        Seg(2, M.ANCHORING, force=(2.0, 0.0, 5.0), vel=(0.0, 0.0, 0.01)),
        Seg(30, M.ANCHORING, vel=(0.0, 0.0, 0.04)),  # the expert still pushes: S stays on
        Seg(40, M.ANCHORING, force=(0.0, 0.0, 12.0)),
        Seg(40, vel=(0.0, 0.0, -0.03)),
        Seg(1, M.FREE, force=(0.0, 0.0, 4.0)),
        Seg(30),
    ]
    demo = synth(segs, seed=15, noise=False)
    xyz = (1, 1, 1, 0, 0, 0)
    cfg = replace(CONFIG, push_through_speed_mps=0.01, anchoring_mask=xyz, force_threshold_n=3.0)
    rec = recover_labels(demo.pose, demo.twist, demo.wrench, cfg)
    plain = recover_labels(demo.pose, demo.twist, demo.wrench, replace(cfg, push_through_speed_mps=0.0))
    fall = np.arange(44, 72)
    assert not plain.contact[fall].any()  # force alone cannot tell the drop from free motion
    assert (rec.mode[fall] == M.ANCHORING).all() and (rec.mask_pre_lead[fall] == xyz).all()
    assert np.max(_angle_deg(rec.frame_pre_lead[fall, :, 2], np.array([0.0, 0.0, 1.0]))) < 1.0  # z = motion
    assert (rec.mode[76:112] == M.ANCHORING).all() and not rec.contact[116:].any()
    # Ŵ during the drop is held at the push measured once the peg seats (nothing resists before).
    held = rec.wrench_pre_lead[fall]
    np.testing.assert_allclose(held, np.tile(held[0], (len(fall), 1)))
    assert held[0, 2] == pytest.approx(12.0, abs=1.0)  # the median of the seat's first two patches


def test_push_wrench_is_expressed_in_sigma_and_z_follows_the_force() -> None:
    demo = synth(SCENARIOS["anchoring"], seed=3)
    rec = recover_labels(demo.pose, demo.twist, demo.wrench, CONFIG)
    push = _interior(demo.mode) & (demo.mode == M.ANCHORING)
    z = rec.frame_pre_lead[push, :, 2]
    assert np.all(np.sum(z * demo.wrench[push, :3], axis=1) > 0)  # z · f ≥ 0: into the surface
    w_tcp = np.einsum("tij,tj->ti", rec.frame_pre_lead[push], rec.wrench_pre_lead[push, :3])
    np.testing.assert_allclose(w_tcp, demo.wrench[push, :3], atol=1e-9)
    # Position axes: "zero" keeps only force-controlled entries.
    slide = synth(SCENARIOS["sliding"], seed=3)
    zeroed = recover_labels(
        slide.pose, slide.twist, slide.wrench, replace(CONFIG, position_axes_wrench="zero")
    )
    assert not np.any(zeroed.wrench_pre_lead * (1 - zeroed.mask_pre_lead))


def test_isotropic_mask_labels_the_tcp_frame_and_keeps_the_sideways_push() -> None:
    """With S = fx fy fz (isotropic gains), Σ changes nothing: the label is Σ = TCP and Ŵ the measured
    force in the TCP frame, so a push tilted sideways (a rim slide) stays a sideways Ŵ, not a tilted Σ."""
    tilted = [Seg(30), Seg(120, M.ANCHORING, force=(2.0, -1.5, 4.0)), Seg(30)]
    demo = synth(tilted, seed=5)
    cfg = replace(CONFIG, anchoring_mask=(1, 1, 1, 0, 0, 0))
    per_patch = recover_labels(demo.pose, demo.twist, demo.wrench, cfg)
    iso = recover_labels(demo.pose, demo.twist, demo.wrench, replace(cfg, isotropic_tcp_frame=True))
    push = _interior(demo.mode) & (demo.mode == M.ANCHORING)
    assert np.all(iso.mode[push] == M.ANCHORING)
    np.testing.assert_allclose(iso.frame_pre_lead[push], np.broadcast_to(np.eye(3), (push.sum(), 3, 3)))
    np.testing.assert_allclose(iso.wrench_pre_lead[push, :3], demo.wrench[push, :3], atol=1e-9)
    assert np.median(np.abs(iso.wrench_pre_lead[push, 0])) > 1.5
    # Without it Σ's z follows the force and the sideways part is (mostly) gone from Ŵ.
    assert np.median(np.abs(per_patch.wrench_pre_lead[push, 0])) < 0.5
    # Both describe the same base-frame command, Σ Ŵ.
    w_a = np.einsum("tij,tj->ti", per_patch.frame_pre_lead[push], per_patch.wrench_pre_lead[push, :3])
    np.testing.assert_allclose(w_a, iso.wrench_pre_lead[push, :3], atol=1e-9)


def test_wrench_lead_labels_each_contact_step_with_the_next_measurement() -> None:
    demo = synth([Seg(30), Seg(60, M.ANCHORING, force=(0.0, 0.0, 6.0)), Seg(30)], seed=6)
    plain = recover_labels(demo.pose, demo.twist, demo.wrench, CONFIG)
    led = recover_labels(demo.pose, demo.twist, demo.wrench, replace(CONFIG, wrench_lead_steps=1))
    contact = np.flatnonzero(led.contact)
    first, last = contact[0], contact[-1]
    w_tcp = np.einsum("tij,tj->ti", led.frame_pre_lead, led.wrench_pre_lead[:, :3])
    np.testing.assert_allclose(w_tcp[first:last], demo.wrench[first + 1 : last + 1, :3], atol=1e-9)
    np.testing.assert_allclose(w_tcp[last], demo.wrench[last, :3], atol=1e-9)  # clipped at the run's end
    np.testing.assert_array_equal(led.mask_pre_lead, plain.mask_pre_lead)  # only Ŵ moves
    with pytest.raises(ConfigError, match="wrench_lead_steps"):
        replace(CONFIG, wrench_lead_steps=-1)


def test_pivoting_asks_for_zero_force() -> None:
    demo = synth(SCENARIOS["pivoting"], seed=4)
    rec = recover_labels(demo.pose, demo.twist, demo.wrench, CONFIG)
    piv = rec.mode == M.PIVOTING
    assert piv.sum() > 60 and not rec.wrench_pre_lead[piv, :3].any()
    kept = recover_labels(demo.pose, demo.twist, demo.wrench, replace(CONFIG, pivot_zero_force=False))
    assert np.all(np.abs(kept.wrench_pre_lead[piv & _interior(demo.mode), 2] - 8.0) < 1.5)


def test_degenerate_x_parallel_to_z_falls_back_to_a_fixed_tcp_axis() -> None:
    z = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(orthonormal_frame(z, np.array([0.0, 0.01, 1.0]), 0.98), np.eye(3), atol=1e-12)
    np.testing.assert_allclose(orthonormal_frame(z, None, 0.98), np.eye(3), atol=1e-12)
    r = orthonormal_frame(np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), 0.98)  # TCP x ∥ z → TCP y
    np.testing.assert_allclose(r[:, 0], [0.0, 1.0, 0.0], atol=1e-12)
    _check_frames(r[None])
    # An insertion that moves along its own force: x would be parallel to z.
    demo = synth(
        [Seg(30), Seg(60, M.ANCHORING, force=(0.0, 0.0, 12.0), vel=(0.0, 0.0, 0.015))], seed=5, noise=False
    )
    rec = recover_labels(demo.pose, demo.twist, demo.wrench, CONFIG)
    push = _interior(demo.mode) & (demo.mode == M.ANCHORING)
    np.testing.assert_allclose(
        rec.frame_pre_lead[push], np.broadcast_to(np.eye(3), (int(push.sum()), 3, 3)), atol=1e-6
    )


def test_smoothing_removes_single_patch_blips() -> None:
    segs = [
        Seg(40),
        Seg(60, M.SLIDING, force=(0.0, 0.0, 10.0), vel=(0.05, 0.0, 0.0)),
        Seg(4, M.SLIDING, force=(0.0, 0.0, 10.0), vel=(0.016, 0.0, 0.0)),  # one patch that barely stops
        Seg(60, M.SLIDING, force=(0.0, 0.0, 10.0), vel=(0.05, 0.0, 0.0)),
        Seg(40),
        Seg(4, M.FREE, force=(4.0, 0.0, 0.0)),  # a bump in free space, one patch long
        Seg(40),
    ]
    demo = synth(segs, seed=6, noise=False)
    raw = recover_labels(
        demo.pose,
        demo.twist,
        demo.wrench,
        replace(CONFIG, uncertain_confidence=0.0, short_run_confidence=0.0),
    )
    assert (raw.mode[100:104] == M.ANCHORING).all()  # the blips exist unsmoothed
    assert raw.contact[204:212].any()
    rec = recover_labels(demo.pose, demo.twist, demo.wrench, CONFIG)
    steps = np.arange(len(demo.mode))
    keep = _interior(demo.mode, margin=4) | ((steps >= 98) & (steps < 106))
    np.testing.assert_array_equal(rec.mode[keep], demo.mode[keep])
    assert not rec.contact[180:].any()
    # The result is piecewise constant: one contact run with one frame.
    assert len(np.unique(rec.frame_6d_pre_lead[rec.contact], axis=0)) == 1


def test_lead_the_switch_anticipates_contact_by_the_horizon_and_releases_early() -> None:
    demo = synth(SCENARIOS["sliding"], seed=7)
    cfg = replace(CONFIG, lead_horizon_steps=20, release_fraction=0.5)
    rec = recover_labels(demo.pose, demo.twist, demo.wrench, cfg)
    onset = int(np.flatnonzero(rec.contact)[0])
    end = int(np.flatnonzero(rec.contact)[-1]) + 1
    target_on = np.flatnonzero(rec.mask.any(axis=1))
    assert target_on[0] == onset - 20
    np.testing.assert_array_equal(rec.mask[onset - 20 : onset], np.tile(rec.mask_pre_lead[onset], (20, 1)))
    np.testing.assert_allclose(rec.frame[onset - 20 : onset], np.tile(rec.frame_pre_lead[onset], (20, 1, 1)))
    assert np.all(np.abs(rec.wrench[onset - 20 : onset, 2] - 10.0) < 1.0)  # the held force, not the ramp
    assert target_on[-1] + 1 == end - 9  # released once < 10 of the coming 20 steps are contact
    assert not rec.mask[end - 9 :].any() and not rec.wrench[end - 9 :].any()
    # The pre-lead fields are untouched, and lead=False leaves the targets equal to them.
    plain = recover_labels(demo.pose, demo.twist, demo.wrench, cfg, lead=False)
    np.testing.assert_array_equal(plain.mask, rec.mask_pre_lead)
    np.testing.assert_array_equal(plain.mask, plain.mask_pre_lead)
    assert rec.lead and not plain.lead


def test_twist_from_pose_matches_an_analytic_screw_motion() -> None:
    w, r, c = 1.2, 0.1, 0.03
    t = np.arange(200) * DT
    tilt = _exp_so3(np.array([0.3, -0.2, 0.1]))
    pose = np.zeros((len(t), 8))
    true = np.zeros((len(t), 6))
    for i, ti in enumerate(t):
        rot = _exp_so3(np.array([0.0, 0.0, w * ti])) @ tilt
        pos_dot = np.array([-r * w * np.sin(w * ti), r * w * np.cos(w * ti), c])
        pose[i, :3] = [r * np.cos(w * ti), r * np.sin(w * ti), c * ti]
        q = _quat(rot)
        pose[i, 3:7] = q if i % 2 else -q  # the quaternion's sign must not matter
        true[i, :3], true[i, 3:] = rot.T @ pos_dot, rot.T @ np.array([0.0, 0.0, w])
    twist = twist_from_pose(pose, DT)
    np.testing.assert_allclose(twist[1:-1], true[1:-1], atol=1e-4)
    np.testing.assert_allclose(twist[[0, -1]], true[[0, -1]], atol=2e-3)  # one-sided at the ends
    assert twist_from_pose(pose[:1], DT).shape == (1, 6) and not twist_from_pose(pose[:1], DT).any()
    np.testing.assert_allclose(quat_wxyz_to_matrix(pose[5, 3:7]), _exp_so3(np.array([0, 0, w * t[5]])) @ tilt)
    # Without a twist, recovery differentiates the pose and still finds the sliding contact.
    demo = synth(SCENARIOS["sliding"], seed=8)
    rec = recover_labels(demo.pose, None, demo.wrench, CONFIG)
    keep = _interior(demo.mode)
    np.testing.assert_array_equal(rec.mode[keep], demo.mode[keep])


def _hand_labels(mask: np.ndarray, frame: np.ndarray, wrench: np.ndarray | None = None) -> RecoveredLabels:
    n = len(mask)
    mode = np.where(mask.any(axis=1), int(M.SLIDING), int(M.FREE))
    return RecoveredLabels(
        frame=np.tile(np.eye(3), (n, 1, 1)),
        frame_6d=frames_to_6d(np.tile(np.eye(3), (n, 1, 1))),
        mask=np.ones((n, 6)),  # lead targets differ on purpose: agreement must ignore them
        wrench=np.zeros((n, 6)),
        contact=mode != M.FREE,
        mode=mode,
        confidence=np.ones(n),
        frame_pre_lead=frame,
        frame_6d_pre_lead=frames_to_6d(frame),
        mask_pre_lead=mask,
        wrench_pre_lead=np.zeros((n, 6)) if wrench is None else wrench,
        lead=True,
    )


def _rot_x(deg: float) -> np.ndarray:
    return _exp_so3(np.array([np.radians(deg), 0.0, 0.0]))


def test_label_agreement_definitions_on_hand_made_cases() -> None:
    free, slide, anchor = MODE_MASKS[M.FREE], MODE_MASKS[M.SLIDING], MODE_MASKS[M.ANCHORING]
    rec_mask = np.stack([free, free, slide, slide, slide, slide])
    exp_mask = np.stack([free, free, free, slide, anchor, slide])  # 2 free-free steps do not count
    rec_frame = np.stack([np.eye(3), np.eye(3), np.eye(3), _rot_x(10), _rot_x(30), _rot_x(20)])
    exp_frame_6d = frames_to_6d(np.tile(np.eye(3), (6, 1, 1)))
    out = label_agreement(_hand_labels(rec_mask, rec_frame), exp_mask, exp_frame_6d)
    assert out["mask_agreement"] == pytest.approx(2 / 4)  # counted: steps 2..5; match: 3 and 5
    assert out["normal_angle_deg_median"] == pytest.approx(20.0)  # over expert contact steps 3, 4, 5
    # All free on both sides: nothing counts.
    none = label_agreement(
        _hand_labels(np.zeros((3, 6)), np.tile(np.eye(3), (3, 1, 1))), np.zeros((3, 6)), exp_frame_6d[:3]
    )
    assert np.isnan(none["mask_agreement"]) and np.isnan(none["normal_angle_deg_median"])
    # A flipped normal is 180°, not 0°: z's sign is part of the label.
    flipped = label_agreement(
        _hand_labels(rec_mask[:4], np.tile(_rot_x(180), (4, 1, 1))), exp_mask[:4], exp_frame_6d[:4]
    )
    assert flipped["normal_angle_deg_median"] == pytest.approx(180.0)
    with pytest.raises(LabelError, match=r"expert_mask: expected shape \(6, 6\)"):
        label_agreement(_hand_labels(rec_mask, rec_frame), exp_mask[:5], exp_frame_6d)
    # Ŵ: the force each side asks for on its own force axes, compared in the TCP frame over the expert's
    # contact steps. A zeroed push (Flip Box's old pivoting labels) is the whole push wrong.
    exp_wrench = np.tile([0.0, 0.0, 6.0, 0.0, 0.0, 0.0], (6, 1))
    same = np.tile([2.0, 0.0, 6.0, 0.0, 0.0, 0.0], (6, 1))  # x is a position axis of the slide: ignored
    eye = np.tile(np.eye(3), (6, 1, 1))
    exact = label_agreement(_hand_labels(exp_mask, eye, same), exp_mask, exp_frame_6d, exp_wrench)
    assert exact["force_error_n_median"] == pytest.approx(0.0)
    zeroed = label_agreement(
        _hand_labels(exp_mask, eye, np.zeros((6, 6))), exp_mask, exp_frame_6d, exp_wrench
    )
    assert zeroed["force_error_n_median"] == pytest.approx(6.0)
    tilted = label_agreement(
        _hand_labels(exp_mask, np.tile(_rot_x(30), (6, 1, 1)), same), exp_mask, exp_frame_6d, exp_wrench
    )
    assert tilted["force_error_n_median"] == pytest.approx(2 * 6.0 * np.sin(np.radians(15.0)))
    assert "force_error_n_median" not in out  # without the expert's wrench


def _episode(demo: Demo, index: int, *, with_twist: bool = True) -> EpisodeArrays:
    mask = MODE_MASKS[demo.mode]
    normal = np.where(demo.mode[:, None] == M.FREE, [0.0, 0.0, 1.0], demo.normal)
    frame = np.stack([orthonormal_frame(z, None, 0.98) for z in normal])
    arrays = {
        "observation.state": demo.pose.astype(np.float32),
        "observation.wrench": demo.wrench.astype(np.float32),
        "expert.mask": mask,
        "expert.frame": frames_to_6d(frame).astype(np.float32),
    }
    if with_twist:
        arrays["observation.twist"] = demo.twist.astype(np.float32)
    return EpisodeArrays(index, arrays, "wipe", 50.0)


def test_evaluate_against_expert_pools_episodes() -> None:
    eps = [_episode(synth(SCENARIOS[n], seed=9 + i), i) for i, n in enumerate(sorted(SCENARIOS))]
    out = evaluate_against_expert(eps, CONFIG)
    assert out["steps"] == sum(e.length for e in eps) and out["episodes"] == 4
    assert out["mask_agreement"] >= 0.9 and out["normal_angle_deg_median"] < 3.0
    assert out["contact_steps"] == sum(int((e["expert.mask"].any(axis=1)).sum()) for e in eps)
    eps_no_twist = [_episode(synth(SCENARIOS["sliding"], seed=13), 0, with_twist=False)]
    assert evaluate_against_expert(eps_no_twist, CONFIG)["mask_agreement"] >= 0.9
    with pytest.raises(LabelError, match=r"recorded at 30\.0 Hz"):
        evaluate_against_expert([replace(eps[0], fps=30.0)], CONFIG)


def test_label_dataset_writes_beside_and_reloads(tmp_path: Path) -> None:
    features = demo_features(image_hw=(8, 8), with_twist=False)
    demos = [
        synth([Seg(20), Seg(40, M.SLIDING, force=(0.0, 0.0, 10.0), vel=(0.05, 0.0, 0.0)), Seg(10)], seed=20),
        synth([Seg(20), Seg(40, M.SCREWING, force=(0, 0, 6.0), torque=(0, 0, 0.8), omega=(0, 0, 1.0))]),
    ]
    root = tmp_path / "demos"
    image = np.zeros((8, 8, 3), dtype=np.uint8)
    with DemoWriter(root, features=features, fps=50) as writer:
        for demo in demos:
            for t in range(len(demo.mode)):
                writer.add_frame(
                    {
                        "task": "wipe",
                        "observation.images.global": image,
                        "observation.images.wrist": image,
                        "observation.state": demo.pose[t],
                        "observation.wrench": demo.wrench[t],
                        "action": demo.pose[min(t + 1, len(demo.mode) - 1)],
                        "expert.frame": np.r_[1.0, 0, 0, 0, 1, 0],
                        "expert.mask": MODE_MASKS[demo.mode[t]],
                        "expert.wrench": np.zeros(6),
                        "expert.phase": [0.0],
                    }
                )
            writer.save_episode()
    with pytest.raises(LabelError, match="no labels at"):
        load_labels(root)
    out = label_dataset(root, "wipe_curve")
    assert out == labels_dir(root) == root / "fp2_labels"
    assert sorted(p.name for p in out.iterdir()) == ["labels.json", "labels.safetensors"]
    assert not [p for p in root.iterdir() if p.name.startswith(".")]  # no temp dirs left behind
    labels = load_labels(root)
    assert labels.config == TASK_LABEL_CONFIGS["wipe_curve"] and labels.lead
    assert labels.twist_source.startswith("finite differences")
    assert sorted(labels.episodes) == [0, 1] and len(labels[1]) == len(demos[1].mode)
    eps = load_episode_arrays(root)  # the dataset still reads, and labels equal a fresh recovery
    fresh = recover_labels(eps[1]["observation.state"], None, eps[1]["observation.wrench"], labels.config)
    np.testing.assert_array_equal(labels[1].mask, fresh.mask)
    np.testing.assert_array_equal(labels[1].mode, fresh.mode)
    np.testing.assert_allclose(labels[1].frame_6d, fresh.frame_6d, atol=1e-6)
    np.testing.assert_allclose(labels[1].wrench_pre_lead, fresh.wrench_pre_lead, atol=1e-4)
    assert (labels[1].mode[_interior(demos[1].mode)] == demos[1].mode[_interior(demos[1].mode)]).all()
    label_dataset(root, replace(CONFIG, lead_horizon_steps=5), lead=False)  # relabelling replaces atomically
    relabelled = load_labels(root)
    assert relabelled.config.lead_horizon_steps == 5 and not relabelled.lead
    # Labels that are self-consistent but 3 steps short of the dataset's episode 1 are refused.
    header = json.loads((out / "labels.json").read_text())
    tensors = load_file(str(out / "labels.safetensors"))
    save_file({k: np.ascontiguousarray(v[:-3]) for k, v in tensors.items()}, str(out / "labels.safetensors"))
    header["episodes"]["1"] -= 3
    (out / "labels.json").write_text(json.dumps(header))
    with pytest.raises(LabelError, match=r"do not match the dataset's episodes .* \{1: \(57, 60\)\}"):
        load_labels(root)
    header["episodes"]["1"] += 1
    (out / "labels.json").write_text(json.dumps(header))
    with pytest.raises(LabelError, match="rows, the header lists"):
        load_labels(root, check_dataset=False)
    with pytest.raises(LabelError, match="no episode 7"):
        labels[7]


def test_bad_inputs_give_clear_errors() -> None:
    demo = synth(SCENARIOS["sliding"][:1], seed=0)
    with pytest.raises(LabelError, match=r"pose: expected shape \(T, 8\)"):
        recover_labels(demo.pose[:, :7], demo.twist, demo.wrench, CONFIG)
    with pytest.raises(LabelError, match=r"wrench: expected shape \(T, 6\)"):
        recover_labels(demo.pose, demo.twist, demo.wrench[:, :3], CONFIG)
    with pytest.raises(LabelError, match="same number of steps"):
        recover_labels(demo.pose, demo.twist[:-1], demo.wrench, CONFIG)
    bad = demo.wrench.copy()
    bad[7, 2] = np.nan
    with pytest.raises(LabelError, match="wrench: NaN/Inf at 1 step"):
        recover_labels(demo.pose, demo.twist, bad, CONFIG)
    with pytest.raises(ValueError, match="dt_s"):
        twist_from_pose(demo.pose, 0.0)
    with pytest.raises(ConfigError, match="patch_steps"):
        LabelConfig(patch_steps=0)
    with pytest.raises(ConfigError, match="screw_alignment"):
        LabelConfig(screw_alignment=1.5)
    with pytest.raises(ValueError, match="frame_6d: some rows have parallel columns"):
        frames_from_6d(np.array([[1.0, 0, 0, 2.0, 0, 0]]))


def test_configs_and_6d_convention() -> None:
    assert set(TASK_LABEL_CONFIGS) == {"flip_box", "insert_ev_charger", "insert_peg", "wipe_curve"}
    push_z = (0, 0, 1, 0, 0, 0)
    overrides = ["patch_steps=5", "position_axes_wrench=zero", "anchoring_mask=[0,0,1,0,0,0]"]
    cfg = apply_overrides(TASK_LABEL_CONFIGS["flip_box"], overrides)
    assert cfg.patch_steps == 5 and cfg.position_axes_wrench == "zero" and cfg.anchoring_mask == push_z
    np.testing.assert_array_equal(mode_masks(LabelConfig()), MODE_MASKS)
    np.testing.assert_array_equal(mode_masks(cfg)[M.ANCHORING], [0, 0, 1, 0, 0, 0])
    with pytest.raises(ConfigError, match="anchoring_mask"):
        LabelConfig(anchoring_mask=(1, 1, 1))
    # A task's own mask per mode reaches the recovered S.
    demo = synth(SCENARIOS["anchoring"], seed=14)
    rec = recover_labels(demo.pose, demo.twist, demo.wrench, replace(CONFIG, anchoring_mask=push_z))
    np.testing.assert_array_equal(np.unique(rec.mask_pre_lead[rec.contact], axis=0), [[0, 0, 1, 0, 0, 0]])
    rng = np.random.default_rng(0)
    r6 = rng.normal(size=(5, 6))
    np.testing.assert_allclose(frames_from_6d(r6), np.stack([rot6d_to_mat(v) for v in r6]), atol=1e-12)
    # Short and one-step demos still get labels of the right shapes.
    for n in (1, 3):
        rec = recover_labels(
            np.tile([0, 0, 0, 1.0, 0, 0, 0, 1], (n, 1)), np.zeros((n, 6)), np.zeros((n, 6)), CONFIG
        )
        assert rec.frame.shape == (n, 3, 3) and rec.mask.shape == (n, 6) and not rec.contact.any()


SIM_TASKS = ("flip_box", "insert_ev_charger", "insert_peg", "wipe_curve")


def _expert_episodes(task: str, seeds: range) -> list[EpisodeArrays]:
    """Run the task's scripted expert (no images) and keep what a recorded dataset would hold."""
    tasks = pytest.importorskip("fp2_plugins.mujoco.tasks")
    rollouts = pytest.importorskip("fp2_plugins.mujoco.rollouts")
    env = tasks.make_task_env(task, (), None, render_images=False)
    episodes = []
    try:
        for seed in seeds:
            records = rollouts.run_expert(env, seed, keep_records=True).records
            labels = [rollouts.expert_label_features(r.command, r.phase) for r in records]
            arrays = {
                "observation.state": np.stack([r.observation["agent_pos"] for r in records]),
                "observation.wrench": np.stack([r.observation["wrench"] for r in records]),
                "observation.twist": np.stack([r.twist_tcp for r in records]),
                **{
                    k: np.stack([lab[k] for lab in labels])
                    for k in ("expert.mask", "expert.frame", "expert.wrench")
                },
            }
            episodes.append(EpisodeArrays(seed, arrays, task, 50.0))
    finally:
        env.close()
    return episodes


# The acceptance target is ≤ 10° on every task; a task that cannot meet it yet gets a pinned entry here.
NORMAL_ANGLE_LIMIT_DEG: dict[str, float] = {}
# Median |f_expert − f_recovered| (N). Measured on seeds 300-309 (`fp2 labels --task T --episodes 10
# --seed 300`): flip 1.30 ± 0.08 (3.1 while pivoting zeroed the push), EV 1.93 ± 0.23 (the latch gives
# under a push the measurement does not see), peg 0.36 ± 0.06, wipe 0.29 ± 0.03.
FORCE_ERROR_LIMIT_N: dict[str, float] = {
    "flip_box": 2.0,
    "insert_ev_charger": 3.5,
    "insert_peg": 1.0,
    "wipe_curve": 1.0,
}


@pytest.mark.parametrize("task", SIM_TASKS)
def test_recovered_labels_agree_with_each_sim_expert(task: str) -> None:
    """The acceptance numbers (mask agreement ≥ 0.85, median normal error ≤ 10° per task, the median force
    error under each task's pinned limit), held with a margin
    of three standard errors of the per-episode values over 10 episodes: contact outcomes differ slightly
    between CPUs, so a figure pinned to a few seeds passes on one machine and fails on the next."""
    out = evaluate_against_expert(_expert_episodes(task, range(300, 310)), TASK_LABEL_CONFIGS[task])
    assert out["mask_steps"] > 150 and out["contact_steps"] > 150
    assert out["mask_agreement"] - 3 * out["mask_agreement_se"] >= 0.85, out
    limit = NORMAL_ANGLE_LIMIT_DEG.get(task, 10.0)
    assert out["normal_angle_deg_median"] + 3 * out["normal_angle_deg_median_se"] <= limit, out
    force_limit = FORCE_ERROR_LIMIT_N[task]
    assert out["force_error_n_median"] + 3 * out["force_error_n_median_se"] <= force_limit, out


def test_pivot_normal_removes_drag_along_the_rotation_axis() -> None:
    """A face pivoting about TCP y with normal z: stiction drag along y tilts the mean force; with
    pivot_normal the recovered z is orthogonal to ω̂ again, and a screwing or still contact is untouched."""
    rng = np.random.default_rng(7)
    n = 8
    normal = np.array([np.sin(0.1), 0.0, np.cos(0.1)])  # true normal, ⟂ the pivot axis (TCP y)
    force = np.outer(rng.uniform(4.0, 8.0, n), normal) + np.array([0.0, 1.5, 0.0])  # drag along the axis
    torque = np.zeros((n, 3))
    vel = np.tile([0.05, 0.0, 0.01], (n, 1))
    omega = np.tile([0.0, -0.5, 0.0], (n, 1))
    off = replace(LabelConfig(remove_friction=False), pivot_normal=False)
    on = replace(off, pivot_normal=True)

    def angle_deg(rot: np.ndarray) -> float:
        return float(np.degrees(np.arccos(np.clip(rot[:, 2] @ normal, -1.0, 1.0))))

    assert angle_deg(estimate_frame(force, torque, vel, omega, off).rot) > 10.0
    rot = estimate_frame(force, torque, vel, omega, on).rot
    assert angle_deg(rot) < 1e-6
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-9)
    # Screwing (ω along the force), a rotation far off the plane ⟂ z, and a still contact keep the plain
    # estimate.
    f_hat = force.mean(axis=0) / np.linalg.norm(force.mean(axis=0))
    tilted = np.cos(0.4) * f_hat + np.sin(0.4) * np.array([0.0, 1.0, 0.0])
    for w in (np.tile(0.5 * f_hat, (n, 1)), np.tile(0.5 * tilted, (n, 1)), np.zeros((n, 3))):
        np.testing.assert_allclose(
            estimate_frame(force, torque, vel, w, on).rot, estimate_frame(force, torque, vel, w, off).rot
        )

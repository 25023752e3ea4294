"""Re-timing learned chunks (issue 12): smoothing fit, blending at switches, exact chunk timing.

The scenario tests drive :class:`fp2.runtime.reference.ReferenceGenerator` at 50 Hz through six
50-waypoint chunks at 15 Hz, one every 0.5 s, 0.3 s latency (:mod:`fp2.bench.retime`), and compare the
runtime's re-timing with the pre-issue one (interpolation, instant switch, no timestamps).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fp2.backend import RFMOutput
from fp2.bench.retime import LATE_STARTS_S, RetimeScenario, late_start_sweep, run_scenario, true_pose
from fp2.control.alignment import align_chunk
from fp2.control.blend import blend_onto_committed, smoothstep
from fp2.control.quat import quat_angle_distance, quat_exp
from fp2.control.spline import MotionState, SplineConfig, retime_chunk
from fp2.control.spline_fit import fit_quintic, noise_sigma
from fp2.runtime.config import RUNTIME_SPLINE, RuntimeConfig
from fp2.runtime.reference import ReferenceGenerator

P = 1.0 / 15.0
BEFORE = RuntimeConfig(spline=SplineConfig())  # interpolate, switch at once
SEEDS = range(5)


def _runs(config: RuntimeConfig | None = None, **kw: float) -> list:
    return [run_scenario(RetimeScenario(seed=s, **kw), config) for s in SEEDS]


# ------------------------------------------------------------------------------------ the cases
def test_waypoint_noise_is_averaged_out_not_amplified() -> None:
    after = _runs(noise_mm=0.5)
    before = _runs(BEFORE, noise_mm=0.5)
    assert max(r.deviation_mm.max() for r in after) <= 1.0
    assert max(r.deviation_mm.max() for r in before) > 2.0  # the amplification, reproduced
    for r in after:
        assert r.speed_ratio.min() >= 0.5 and r.speed_ratio.max() <= 2.0


def test_disagreeing_chunks_are_blended_within_their_envelope() -> None:
    after = _runs(offset_mm=3.0)
    before = _runs(BEFORE, offset_mm=3.0)
    for r in after:
        assert r.envelope_excess_mm.max() <= 0.5
        assert r.speed_ratio.min() >= 0.5 and r.speed_ratio.max() <= 2.0
    assert max(r.envelope_excess_mm.max() for r in before) > 3.0
    assert min(r.speed_ratio.min() for r in before) < 0.5 or max(r.speed_ratio.max() for r in before) > 2.0


def test_late_start_chunks_start_at_the_waypoint_due() -> None:
    base = RetimeScenario(n_chunks=3)
    latencies = np.array([0.1, 0.3, 0.5])
    starts = LATE_STARTS_S[::3]  # 0.00, 0.03, … 0.15 s
    after = late_start_sweep(starts, latencies, base)
    assert after.max() <= 1
    untimed = late_start_sweep(starts, latencies, dataclasses.replace(base, timestamped=False))
    assert untimed.max() >= 2  # without the chunk's timing the latency is counted twice


def test_clean_chunks_are_followed_and_switches_stay_c2() -> None:
    for r in _runs():
        assert r.deviation_mm.max() < 0.1
    # C² at every switch: the new trajectory starts in the old one's exact state
    gen = ReferenceGenerator(RuntimeConfig())
    path = true_pose
    gen.reset(path(np.zeros(1))[0], None)
    hist = np.tile(path(np.zeros(1)), (50, 1))
    for i in range(4):
        old = gen.traj
        before_state = gen.motion_state()
        gen.adopt(path(0.5 * i + P * np.arange(50)), P, hist, 0.0)
        after_state = gen.traj.state(0.0)
        if old is not None:
            for name in ("pos", "vel", "acc", "ang_vel", "ang_acc"):
                np.testing.assert_allclose(
                    getattr(after_state, name), getattr(before_state, name), atol=1e-9, err_msg=name
                )
        for _ in range(25):
            gen.next(hold=False)


# ------------------------------------------------------------------------------------------ the fit
def _curve(t: np.ndarray) -> np.ndarray:
    return np.stack([0.3 + 0.08 * np.sin(1.3 * t), 0.1 * np.cos(0.9 * t), 0.3 + 0.03 * t], axis=-1)


def test_fit_holds_the_start_exactly_and_respects_the_tolerance() -> None:
    rng = np.random.default_rng(0)
    t = 0.03 + P * np.arange(40)
    start = np.array([_curve(np.zeros(1))[0], [0.08 * 1.3, 0.0, 0.03], [0.0, -0.1 * 0.81, 0.0]])
    for noise, tol in ((5e-3, 1e-3), (5e-4, 1e-3), (0.0, 1e-3)):
        y = _curve(t) + rng.normal(scale=noise, size=(40, 3))
        sp = fit_quintic(
            t, y, start=start, end=[], groups=[(slice(0, 3), tol)], knot_spacing_s=P, smoothing_s=0.3
        )
        for nu in range(3):
            np.testing.assert_allclose(sp(0.0, nu), start[nu], atol=1e-9)
        rms = math.sqrt(np.mean(np.sum((sp(t) - y) ** 2, axis=1)))
        assert rms <= tol * 1.001
        if noise == 0.0:
            assert rms < 5e-5  # a clean chunk is followed (0.05 mm), not smoothed away


def test_noise_estimate_and_exact_fit_of_a_line() -> None:
    rng = np.random.default_rng(1)
    sigma = noise_sigma(_curve(P * np.arange(400)) + rng.normal(scale=5e-4, size=(400, 3)))
    np.testing.assert_allclose(sigma, 5e-4, rtol=0.3)
    assert np.all(noise_sigma(_curve(P * np.arange(40))) < 3e-5)  # a smooth path: no noise
    t = P * np.arange(12)
    pos = np.stack([0.3 + 0.1 * t, 0.02 * t, 0.4 + 0 * t], axis=1)
    w = np.concatenate([pos, np.tile([0, 1.0, 0, 0], (12, 1))], axis=1)
    start = MotionState(w[0, :3], w[0, 3:], vel=[0.1, 0.02, 0])
    cfg = dataclasses.replace(RUNTIME_SPLINE, end_condition="stop")
    traj = retime_chunk(w[1:], P, first_waypoint_delay_s=P, start=start, config=cfg)
    g = traj.sample_many(P * np.arange(1, 11))
    np.testing.assert_allclose(g.pos, w[1:11, :3], atol=2e-5)  # a line needs no jerk: the fit is exact
    np.testing.assert_allclose(traj.sample(traj.duration_s).vel, 0.0, atol=1e-6)  # "stop" end held


def test_fit_keeps_orientation_sign_flip_invariance_and_spin_rate() -> None:
    """A 170° turn about z with random quaternion signs: the fit turns at the true, constant rate."""
    rng = np.random.default_rng(2)
    t = P * np.arange(40)
    rate = math.radians(170.0) / t[-1]
    w = np.concatenate([np.tile([0.4, 0, 0.3], (40, 1)), quat_exp(np.stack([0 * t, 0 * t, rate * t], 1))], 1)
    flipped = w.copy()
    flipped[:, 3:7] *= rng.choice([-1.0, 1.0], size=(40, 1))
    flipped[3, 3:7] *= -np.sign(flipped[3, 3])
    a = retime_chunk(w, P, config=RUNTIME_SPLINE).sample_grid(200.0)
    b = retime_chunk(flipped, P, config=RUNTIME_SPLINE).sample_grid(200.0)
    assert quat_angle_distance(a.quat, b.quat).max() < 1e-9
    np.testing.assert_allclose(b.ang_vel[:, 2], rate, atol=1e-4)
    assert quat_angle_distance(b.quat[-1], w[-1, 3:]) < 1e-6
    assert np.all(np.einsum("ij,ij->i", b.quat[1:], b.quat[:-1]) > 0)


# ---------------------------------------------------------------------------------------- the blend
def test_blend_stays_between_the_chunks_and_ends_on_the_new_one() -> None:
    t = P * np.arange(30)
    old = np.concatenate([_curve(t), np.tile([0, 1.0, 0, 0], (30, 1))], 1)
    committed = retime_chunk(old, P)
    new = old[3:].copy()
    new[:, :3] += [0.003, -0.003, 0.002]
    times = 0.02 + P * np.arange(len(new))
    out = blend_onto_committed(new, times, committed, 3 * P - 0.02, 0.5)
    ref = committed.sample_many(3 * P - 0.02 + times).pos
    lo, hi = np.minimum(ref, new[:, :3]), np.maximum(ref, new[:, :3])
    assert np.all(out[:, :3] >= lo - 1e-12) and np.all(out[:, :3] <= hi + 1e-12)
    np.testing.assert_allclose(out[times >= 0.5, :3], new[times >= 0.5, :3], atol=1e-12)
    np.testing.assert_allclose(
        out[0, :3], ref[0] + smoothstep(np.array(times[0] / 0.5)) * (new[0, :3] - ref[0])
    )
    np.testing.assert_array_equal(blend_onto_committed(new, times, committed, 0.0, 0.0), new)
    short = blend_onto_committed(new[:2], times[:2], committed, 0.0, 0.5)  # window shrinks to the chunk
    np.testing.assert_allclose(short[-1], new[1], atol=1e-12)


# --------------------------------------------------------------------------------------- the timing
def test_alignment_uses_the_chunk_timing() -> None:
    t_obs = 3.0
    hist = np.concatenate([_curve(t_obs - 0.02 * np.arange(49, -1, -1)), np.tile([0, 1.0, 0, 0], (50, 1))], 1)

    def chunk(first_s: float) -> np.ndarray:
        tt = t_obs + first_s + P * np.arange(30)
        return np.concatenate([_curve(tt), np.tile([0, 1.0, 0, 0], (30, 1))], 1)

    for start_s in (0.0, 0.05, 0.1, 0.15):
        for latency in (0.1, 0.3):
            res = align_chunk(chunk(start_s), P, hist, 0.02, latency, chunk_start_s=start_s)
            due = max(math.ceil((latency - start_s) / P - 1e-9), 0)
            assert res.start_index == due
            assert res.first_waypoint_delay_s == pytest.approx(start_s + due * P - latency)
    # a chunk starting before the observation: the same answer as DTW alone
    res = align_chunk(chunk(-4 * P), P, hist, 0.02, 0.2, chunk_start_s=-4 * P)
    assert res.start_index == 4 + math.ceil(0.2 / P - 1e-9)
    # the arm is demonstrably 6 waypoints behind its timestamps: DTW's match wins over them
    lagging = align_chunk(chunk(-6 * P), P, hist, 0.02, 0.0, chunk_start_s=0.0)
    assert lagging.start_index == 6
    with pytest.raises(ValueError, match="chunk_start_s"):
        align_chunk(chunk(0.0), P, hist, 0.02, 0.0, chunk_start_s=float("nan"))


def test_reference_generator_and_backend_carry_the_timing() -> None:
    import torch

    gen = ReferenceGenerator(RuntimeConfig(chunk_alignment="latency_drop"))
    c = np.concatenate([_curve(P * np.arange(20)), np.tile([0, 1.0, 0, 0], (20, 1))], 1)
    gen.reset(c[0, :7], None)
    assert gen.adopt(c, P, c[:1], 0.3, chunk_start_s=0.1).start_index == 3
    assert gen.adopt(c, P, c[:1], 0.3).start_index == 5
    out_args = (torch.zeros(1, 4, 8), P, torch.zeros(1, 2, 3), torch.ones(1, 2, dtype=torch.bool))
    out = RFMOutput(*out_args)
    assert out.action_start_s is None
    with pytest.raises(ValueError, match="action_start_s"):
        RFMOutput(*out_args, action_start_s=float("inf"))


def test_spline_config_rejects_bad_fit_settings() -> None:
    for kw in ({"fit_tolerance_mm": -1.0}, {"fit_smoothing_s": 0.0}, {"blend_window_s": float("nan")}):
        with pytest.raises(ValueError, match="SplineConfig"):
            SplineConfig(**kw)

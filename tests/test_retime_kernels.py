"""The re-timing kernels (fp2.control.retime_kernels) compute what the NumPy formulas they replace compute."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline

from fp2.control import retime_kernels as rk
from fp2.control.quat import (
    quat_angle_distance,
    quat_conjugate,
    quat_exp,
    quat_log,
    quat_multiply,
    quat_normalize,
    quat_slerp,
    rotvec_rates_to_angular,
    rotvec_unwrap,
)
from fp2.control.spline_fit import _basis_setup


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    return quat_normalize(rng.normal(size=(n, 4)))


@pytest.mark.parametrize("intervals", [1, 2, 7, 49])
def test_basis_is_scipys_bit_for_bit(intervals: int) -> None:
    knots = _basis_setup(intervals)[0]
    u = np.concatenate([np.linspace(0.0, intervals, 41), [0.0, intervals, 0.5 * intervals]])
    ref = BSpline(knots, np.eye(intervals + 5), 5, extrapolate=False)(u)
    got, first = rk.bspline_basis(u, 5, intervals)
    np.testing.assert_array_equal(got, ref)
    for row, f in zip(got, first, strict=True):  # non-zero only in the block starting at `first`
        assert not np.any(np.delete(row, np.arange(f, f + 6)))


def test_pose_rates_match_the_quaternion_formulas() -> None:
    rng = np.random.default_rng(0)
    # small angles (series branch), ordinary ones and ones near π
    r = np.concatenate([rng.normal(scale=s, size=(20, 3)) for s in (1e-3, 0.05, 0.8, 2.5)])
    y = np.concatenate([rng.normal(size=(len(r), 3)), r], axis=1)
    dy, ddy = rng.normal(size=y.shape), rng.normal(size=y.shape)
    q_ref = _unit(rng, 1)[0]
    r_ref = rng.normal(size=(3, 3))
    quat, w, a = rk.pose_rates(q_ref, r_ref, y, dy, ddy)
    omega, alpha = rotvec_rates_to_angular(r, dy[:, 3:], ddy[:, 3:])
    np.testing.assert_allclose(quat, quat_multiply(q_ref, quat_exp(r)), rtol=0, atol=1e-14)
    np.testing.assert_allclose(w, omega @ r_ref.T, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a, alpha @ r_ref.T, rtol=1e-12, atol=1e-12)
    q_only, none_w, none_a = rk.pose_rates(q_ref, r_ref, y, None, None)
    np.testing.assert_array_equal(q_only, quat)
    assert none_w is None and none_a is None


def test_relative_rotvecs_match_log_and_unwrap() -> None:
    rng = np.random.default_rng(1)
    q_ref = _unit(rng, 1)[0]
    # a spin through more than π about one axis, with random sign flips: the log wraps and is unwrapped
    angles = np.linspace(0.0, 5.0, 40)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    q = quat_multiply(q_ref, quat_exp(angles[:, None] * axis))
    q *= rng.choice([-1.0, 1.0], size=(len(q), 1))
    ref = rotvec_unwrap(quat_log(quat_multiply(quat_conjugate(q_ref), q)))
    got = rk.relative_rotvecs(q_ref, q)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), angles, atol=1e-9)  # continuous past π


def test_slerp_rows_match_quat_slerp() -> None:
    rng = np.random.default_rng(2)
    q0, q1 = _unit(rng, 50), _unit(rng, 50)
    q1[:5] = -q0[:5] * (1 + 1e-9)  # the same rotation, opposite sign: the near-identical branch
    t = rng.uniform(size=50)
    np.testing.assert_allclose(rk.slerp_rows(q0, q1, t), quat_slerp(q0, q1, t), rtol=0, atol=1e-14)


def test_pair_costs_and_dtw_match_the_numpy_formulas() -> None:
    rng = np.random.default_rng(3)
    hist = np.concatenate([rng.normal(size=(12, 3)), _unit(rng, 12)], axis=1)
    win = np.concatenate([rng.normal(size=(9, 3)), _unit(rng, 9)], axis=1)
    period = 1.0 / 15.0
    dp = hist[:, None, :3] - win[None, :, :3]
    dv = np.gradient(hist[:, :3], period, axis=0)[:, None] - np.gradient(win[:, :3], period, axis=0)[None]
    ref = (
        np.linalg.norm(dp, axis=-1)
        + 0.1 * quat_angle_distance(hist[:, None, 3:], win[None, :, 3:])
        + 0.2 * np.linalg.norm(dv, axis=-1)
    )
    cost = rk.pair_costs(hist, win, period, 0.1, 0.2)
    np.testing.assert_allclose(cost, ref, rtol=1e-13, atol=1e-13)
    # the vectorised recursion the DTW kernel replaced, bit for bit
    row = cost[0].copy()
    for c in cost[1:]:
        m = c + np.minimum(row, np.concatenate([[np.inf], row[:-1]]))
        p = np.cumsum(c)
        row = p + np.minimum.accumulate(m - p)
    np.testing.assert_array_equal(rk.dtw_open_end(cost), row)


def test_noise_kernel_is_the_median_absolute_third_difference() -> None:
    y = np.random.default_rng(4).normal(size=(37, 5))
    np.testing.assert_array_equal(
        rk.median_abs_third_difference(y), np.median(np.abs(np.diff(y, 3, axis=0)), axis=0)
    )

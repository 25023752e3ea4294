"""Smoothing quintic B-spline: the least-squares fit of noisy waypoints within a deviation tolerance.

Interpolating a learned chunk passes the trajectory through every noisy waypoint and amplifies the noise
(a quintic through 0.5 mm of i.i.d. noise swings by several mm between the knots). :func:`fit_quintic`
instead minimises

    Σ_j ‖y(t_j) − y_j‖² + μ ∫ ‖y'''(u)‖² du      (u: time in units of the knot spacing h)

over clamped quintic B-splines with uniform knots, subject to exact boundary conditions (the commanded
position, velocity and acceleration at t = 0, so a new chunk still continues the old one C²). The jerk
weight μ is the largest for which the RMS deviation from the data stays within the noise level measured
in the data (:func:`noise_sigma`), and within the tolerance, for every group of columns (position in m,
rotation in rad). This is Reinsch's discrepancy criterion: a clean chunk is followed closely, noise is
averaged out, and the deviation never exceeds the tolerance. μ is also capped at ``(τ / h)⁶`` for a
time scale τ = ``smoothing_s`` (i.e. a weight τ⁶ on ∫‖d³y/dt³‖² dt against one squared residual per
knot spacing), so the fit never flattens motion slower than τ.

The normal equations are banded (bandwidth 5): the search runs over a grid of μ (half decades) from the
largest down, one banded Cholesky per weight, until the residual is within the allowance (a compiled
loop, :func:`fp2.control.retime_kernels.fit_mu_search`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np
from scipy.interpolate import BSpline

from fp2.control.retime_kernels import bspline_basis, fit_quintic_coefficients, median_abs_third_difference

_K = 5
_GAUSS_U, _GAUSS_W = np.polynomial.legendre.leggauss(3)  # exact for the degree-4 integrand (B''')²


def _basis(knots: np.ndarray, n: int, u: np.ndarray, nu: int) -> np.ndarray:
    """(len(u), n) the ``nu``-th derivative of every basis function at ``u``."""
    return BSpline(knots, np.eye(n), _K, extrapolate=False)(u, nu)


def noise_sigma(y: np.ndarray) -> np.ndarray:
    """``(d,)`` estimated standard deviation of i.i.d. noise on each column of ``y (N, d)`` (uniform step).

    Third differences of a smooth path are tiny (step³ × jerk) while those of i.i.d. noise have variance
    20 σ²; the median absolute third difference (robust to a few genuine corners) gives σ.
    """
    if len(y) < 4:
        return np.zeros(y.shape[1])
    return median_abs_third_difference(y) / (0.6745 * math.sqrt(20.0))


@functools.lru_cache(maxsize=64)
def _basis_setup(intervals: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Knots (unit spacing), the jerk penalty, and the derivative rows (0–2) at both ends, per length.

    Penalty: the integral of B3 B3^T (B3: the basis' third derivatives), exact by 3-point Gauss-Legendre
    per knot interval. Read-only (cached)."""
    knots = np.concatenate([np.zeros(_K), np.arange(intervals + 1, dtype=np.float64), np.full(_K, intervals)])
    n = intervals + _K
    uq = (np.arange(intervals)[:, None] + 0.5 * (_GAUSS_U + 1.0)[None]).reshape(-1)
    d3 = _basis(knots, n, uq, 3)
    omega = (d3 * np.tile(0.5 * _GAUSS_W, intervals)[:, None]).T @ d3
    ends = np.array([0.0, float(intervals)])
    start_rows = np.stack([_basis(knots, n, ends, nu)[0] for nu in range(3)])
    end_rows = np.stack([_basis(knots, n, ends, nu)[1] for nu in range(3)])
    for a in (knots, omega, start_rows, end_rows):
        a.setflags(write=False)
    return knots, omega, start_rows, end_rows


def fit_quintic(
    t_s: np.ndarray,
    y: np.ndarray,
    *,
    start: np.ndarray | None,
    end: Sequence[tuple[int, np.ndarray]],
    groups: Sequence[tuple[slice, float]],
    knot_spacing_s: float,
    smoothing_s: float,
) -> BSpline:
    """The smoothing fit (see the module docstring) as a degree-5 ``BSpline`` over ``[0, t_s[-1]]``.

    Args:
        t_s: (N,) increasing data times, ``t_s[0] >= 0``.
        y: (N, D) data.
        start: ``(3, D)`` value, first and second derivative at t = 0, held exactly (in the clamped basis
            they fix the first three coefficients); None: free.
        end: ``(derivative order, (D,) value)`` conditions at the last time, held by a stiff penalty.
        groups: ``(columns, tolerance)`` pairs: the RMS over the data of ``‖residual[columns]‖`` may
            reach the noise level of those columns, at most ``tolerance`` (same units as the data).
        knot_spacing_s: target spacing of the uniform knots (e.g. the waypoint period).
        smoothing_s: time scale τ of the strongest smoothing, ``μ ≤ (τ / knot spacing)⁶``.
    """
    t = np.asarray(t_s, dtype=np.float64)
    data = np.asarray(y, dtype=np.float64)
    span = float(t[-1])
    intervals = max(1, round(span / knot_spacing_s))
    h = span / intervals  # time unit of the fit: one knot spacing
    knots, omega, start_rows, end_rows = _basis_setup(intervals)
    b, b_first = bspline_basis(np.minimum(t / h, intervals), _K, intervals)  # (N, n), (N,)

    # Start: the first three coefficients solve a lower-triangular system; the rest are free.
    c_fix = np.zeros((0, data.shape[1]))
    if start is not None:
        scaled = np.asarray(start, dtype=np.float64) * (h ** np.arange(3.0))[:, None]
        c_fix = np.linalg.solve(start_rows[:, :3], scaled)
    # End: stiff penalty rows (they touch only the last three coefficients, so the band is kept).
    end_b = end_rows[[nu for nu, _ in end]] if end else np.zeros((0, len(omega)))
    end_v = np.stack([np.asarray(v, dtype=np.float64) * h**nu for nu, v in end]) if end else c_fix[:0]
    sigma = noise_sigma(data)
    allowed = np.array(
        [max(min(tol, float(np.linalg.norm(sigma[cols]))), 1e-12) ** 2 for cols, tol in groups] + [np.inf]
    )
    col_group = np.full(data.shape[1], len(groups), dtype=np.int64)  # the last (unbounded): no group
    for g, (cols, _) in enumerate(groups):
        col_group[cols] = g
    # The largest μ within the allowance, on a grid of half decades.
    grid = np.arange(-6.0, 6.0 * math.log10(max(smoothing_s / h, 0.5)) + 1e-9, 0.5)
    coef, _ = fit_quintic_coefficients(
        b, b_first, data, c_fix, omega, end_b, end_v.reshape(len(end_b), data.shape[1]), 10.0**grid,
        col_group, allowed, _K,
    )  # fmt: skip
    knots_s = knots * h
    knots_s[-(_K + 1) :] = span  # exactly, so that sampling at the duration stays inside the base interval
    return BSpline(knots_s, coef, _K, extrapolate=False)

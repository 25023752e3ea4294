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

The normal equations are banded (bandwidth 5): the search solves a grid of μ (half decades) at once as
one block-diagonal banded Cholesky system.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np
import scipy.linalg
from scipy.interpolate import BSpline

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
    return np.median(np.abs(np.diff(y, 3, axis=0)), axis=0) / (0.6745 * math.sqrt(20.0))


def _upper_bands(m: np.ndarray, u: int) -> np.ndarray:
    """``(u + 1, n)`` upper band storage of a symmetric matrix with bandwidth ``u`` (for solveh_banded)."""
    ab = np.zeros((u + 1, len(m)))
    for d in range(u + 1):
        ab[u - d, d:] = np.diagonal(m, d)
    return ab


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
    b = _basis(knots, len(omega), np.minimum(t / h, intervals), 0)  # (N, n)

    # Start: the first three coefficients solve a lower-triangular system; the rest are free.
    c_fix = np.zeros((0, data.shape[1]))
    if start is not None:
        scaled = np.asarray(start, dtype=np.float64) * (h ** np.arange(3.0))[:, None]
        c_fix = np.linalg.solve(start_rows[:, :3], scaled)
    m = len(c_fix)
    bz = b[:, m:]
    target = data - b[:, :m] @ c_fix
    a_mat = bz.T @ bz
    rhs_data = bz.T @ target
    rhs_pen = omega[m:, :m] @ c_fix
    if end:  # stiff penalty: the end rows touch only the last three coefficients (the band is kept)
        rows = end_rows[[nu for nu, _ in end]]
        vals = np.stack([np.asarray(v, dtype=np.float64) * h**nu for nu, v in end])
        w = 1e8 * max(float(np.trace(a_mat)) / len(a_mat), 1.0)
        a_mat = a_mat + w * rows[:, m:].T @ rows[:, m:]
        rhs_data = rhs_data + w * rows[:, m:].T @ (vals - rows[:, :m] @ c_fix)
    q_mat = omega[m:, m:] + 1e-10 * np.trace(omega) / len(omega) * np.eye(len(a_mat))  # w/o start
    ab_a, ab_q = _upper_bands(a_mat, _K), _upper_bands(q_mat, _K)
    sigma = noise_sigma(data)
    allowed = np.array(
        [max(min(tol, float(np.linalg.norm(sigma[cols]))), 1e-12) ** 2 for cols, tol in groups]
    )

    def solve(log_mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Coefficients ``(K, n − m, D)`` for K weights at once (one block-diagonal banded solve), and
        whether each one's residual is within what is allowed."""
        mu = 10.0**log_mu
        ab = (ab_a[None] + mu[:, None, None] * ab_q[None]).transpose(1, 0, 2).reshape(_K + 1, -1)
        rhs = (rhs_data[None] - mu[:, None, None] * rhs_pen[None]).reshape(-1, data.shape[1])
        z = scipy.linalg.solveh_banded(ab, rhs, check_finite=False).reshape(len(mu), -1, data.shape[1])
        r2 = (np.matmul(bz, z) - target) ** 2
        mse = np.stack([r2[:, :, cols].sum(axis=2).mean(axis=1) for cols, _ in groups], axis=1)
        return z, np.all(mse <= allowed, axis=1)

    # Largest μ within the allowance (residuals grow with μ), on a grid of half decades solved at once.
    grid = np.arange(-6.0, 6.0 * math.log10(max(smoothing_s / h, 0.5)) + 1e-9, 0.5)
    z, ok = solve(grid)
    k = int(np.flatnonzero(ok)[-1]) if ok.any() else 0
    knots_s = knots * h
    knots_s[-(_K + 1) :] = span  # exactly, so that sampling at the duration stays inside the base interval
    return BSpline(knots_s, np.concatenate([c_fix, z[k]]), _K, extrapolate=False)

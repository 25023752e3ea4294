"""The re-timing path's inner loops (alignment costs + DTW, the smoothing fit's basis and μ search).

One chunk switch runs at 2 Hz beside the 50 Hz loop and is budgeted at 2 ms (``fp2 bench``'s
``align_spline_ms``); written as NumPy calls it was dominated by the overhead of ~1000 calls on arrays of
a few dozen elements. These kernels do the same arithmetic in loops, compiled by Numba when available
(:func:`fp2.control.law.compile_kernel`: no fastmath, so no reassociation or FMA contraction — the same
bits on every x86-64 machine, without OpenBLAS/LAPACK's per-CPU kernels), and run as plain Python
otherwise (slowly, with the same results).
"""

from __future__ import annotations

import math

import numpy as np

from fp2.control.law import compile_kernel


def _bspline_basis(u: np.ndarray, k: int, intervals: int, out: np.ndarray, first: np.ndarray) -> None:
    """``out (N, intervals + k)`` = every degree-``k`` basis function at ``u (N,)`` in ``[0, intervals]``;
    ``first (N,)``: the first of the ``k + 1`` columns that can be non-zero in each row.

    Clamped uniform knots ``0 (k + 1 times), 1, …, intervals (k + 1 times)``; the Cox–de Boor recursion in
    the order of scipy's ``BSpline`` evaluation (the same values as ``BSpline(knots, eye(n), k)(u)``).
    """
    n_knots = intervals + 2 * k + 1
    knots = np.empty(n_knots)
    for i in range(n_knots):
        knots[i] = min(max(i - k, 0), intervals)
    h = np.empty(k + 1)
    hh = np.empty(k + 1)
    out[:] = 0.0
    for r in range(u.shape[0]):
        x = u[r]
        ell = k + min(math.floor(x), intervals - 1)  # knots[ell] <= x < knots[ell + 1] (x = end: last)
        h[0] = 1.0
        for j in range(1, k + 1):
            for a in range(j):
                hh[a] = h[a]
            h[0] = 0.0
            for m in range(1, j + 1):
                xb = knots[ell + m]
                xa = knots[ell + m - j]
                if xb == xa:
                    h[m] = 0.0
                    continue
                w = hh[m - 1] / (xb - xa)
                h[m - 1] += w * (xb - x)
                h[m] = w * (x - xa)
        first[r] = ell - k
        for a in range(k + 1):
            out[r, ell - k + a] = h[a]


def _fit_quintic(
    b: np.ndarray,
    b_first: np.ndarray,
    data: np.ndarray,
    c_fix: np.ndarray,
    omega: np.ndarray,
    end_rows: np.ndarray,
    end_vals: np.ndarray,
    mu: np.ndarray,
    col_group: np.ndarray,
    allowed: np.ndarray,
    band: int,
    coef: np.ndarray,
) -> int:
    """The smoothing fit of :func:`fp2.control.spline_fit.fit_quintic` once its inputs are in basis
    form; ``coef (n, D)`` receives the coefficients, the index of the chosen ``mu`` is returned.

    ``b (N, n)``: basis at the data (row r non-zero only in columns ``b_first[r] … + band``);
    ``data (N, D)``; ``c_fix (m, D)``: the coefficients the start conditions fix (m = 0 or 3);
    ``omega (n, n)``: the jerk penalty; ``end_rows (E, n)`` / ``end_vals (E, D)``: end conditions held
    by a stiff penalty (non-zero only in the last ``band`` columns); ``mu (G,)`` ascending weights;
    ``col_group (D,)`` / ``allowed``: each column's group and the group's allowed mean squared residual.

    The normal equations ``(A + μ Q) z = r_d − μ r_p`` of the free coefficients z have bandwidth
    ``band``; one banded Cholesky ``U^T U`` per weight, from the largest down (residuals grow with μ),
    until the residual is within the allowance (``mu[0]``'s solution when none is).
    """
    n_rows, d = data.shape
    n_all = b.shape[1]
    m = c_fix.shape[0]
    n = n_all - m
    n_groups = allowed.shape[0]
    target = np.empty((n_rows, d))
    for r in range(n_rows):
        for col in range(d):
            acc = data[r, col]
            for p in range(m):
                acc -= b[r, p] * c_fix[p, col]
            target[r, col] = acc
    a_mat = np.zeros((n, n))  # upper band only
    rhs_data = np.zeros((n, d))
    for r in range(n_rows):  # B_z^T B_z and B_z^T target from each row's non-zero block
        lo = max(b_first[r], m)
        hi = min(b_first[r] + band + 1, n_all)
        for i in range(lo, hi):
            for j in range(i, hi):
                a_mat[i - m, j - m] += b[r, i] * b[r, j]
            for col in range(d):
                rhs_data[i - m, col] += b[r, i] * target[r, col]
    rhs_pen = np.zeros((n, d))
    for i in range(n):
        for col in range(d):
            acc = 0.0
            for p in range(m):
                acc += omega[i + m, p] * c_fix[p, col]
            rhs_pen[i, col] = acc
    if end_rows.shape[0] > 0:  # the stiff end penalty, scaled to A's mean diagonal
        tr = 0.0
        for i in range(n):
            tr += a_mat[i, i]
        w = 1e8 * max(tr / n, 1.0)
        for e in range(end_rows.shape[0]):
            for col in range(d):
                v = end_vals[e, col]
                for p in range(m):
                    v -= end_rows[e, p] * c_fix[p, col]
                for i in range(n):
                    rhs_data[i, col] += w * end_rows[e, i + m] * v
            for i in range(max(n - band, 0), n):
                for j in range(i, n):
                    a_mat[i, j] += w * end_rows[e, i + m] * end_rows[e, j + m]
    tr_omega = 0.0
    for i in range(n_all):
        tr_omega += omega[i, i]
    ridge = 1e-10 * tr_omega / n_all

    chol = np.zeros((n, n))
    sol = np.empty((n, d))
    mse = np.empty(n_groups)
    fit = np.empty(d)
    for g_i in range(mu.shape[0] - 1, -1, -1):
        mw = mu[g_i]
        for j in range(n):  # U[j, j..j+band] of A + μ (Ω_free + ridge I)
            lo = max(0, j - band)
            acc = a_mat[j, j] + mw * (omega[j + m, j + m] + ridge)
            for p in range(lo, j):
                acc -= chol[p, j] * chol[p, j]
            diag = math.sqrt(acc)
            chol[j, j] = diag
            for c in range(j + 1, min(n, j + band + 1)):
                acc = a_mat[j, c] + mw * omega[j + m, c + m]
                for p in range(max(lo, c - band), j):
                    acc -= chol[p, j] * chol[p, c]
                chol[j, c] = acc / diag
        # Columns innermost: D independent sums per step instead of one dependent chain.
        for j in range(n):  # U^T y = b
            for col in range(d):
                sol[j, col] = rhs_data[j, col] - mw * rhs_pen[j, col]
            for p in range(max(0, j - band), j):
                for col in range(d):
                    sol[j, col] -= chol[p, j] * sol[p, col]
            for col in range(d):
                sol[j, col] /= chol[j, j]
        for j in range(n - 1, -1, -1):  # U z = y
            for p in range(j + 1, min(n, j + band + 1)):
                for col in range(d):
                    sol[j, col] -= chol[j, p] * sol[p, col]
            for col in range(d):
                sol[j, col] /= chol[j, j]
        mse[:] = 0.0
        for r in range(n_rows):
            lo = max(b_first[r], m)
            hi = min(b_first[r] + band + 1, n_all)
            for col in range(d):
                fit[col] = 0.0
            for p in range(lo, hi):
                for col in range(d):
                    fit[col] += b[r, p] * sol[p - m, col]
            for col in range(d):
                res = fit[col] - target[r, col]
                mse[col_group[col]] += res * res
        ok = True
        for g in range(n_groups):
            if mse[g] / n_rows > allowed[g]:
                ok = False
        if ok or g_i == 0:
            for p in range(m):
                for col in range(d):
                    coef[p, col] = c_fix[p, col]
            for p in range(n):
                for col in range(d):
                    coef[p + m, col] = sol[p, col]
            return g_i if ok else 0
    return 0


def _pair_costs(
    hist: np.ndarray,
    win: np.ndarray,
    period_s: float,
    rot_weight: float,
    vel_weight: float,
    out: np.ndarray,
) -> None:
    """``out (K, M)``: the DTW pair cost of every pose of ``hist (K, 7)`` against every pose of
    ``win (M, 7)``, both sampled every ``period_s`` (see :mod:`fp2.control.alignment`; the rotation term
    is ``quat_angle_distance`` and the velocities ``np.gradient``, written out)."""
    vel_hist = np.zeros((hist.shape[0], 3))
    vel_win = np.zeros((win.shape[0], 3))
    for poses, vel in ((hist, vel_hist), (win, vel_win)):
        n = poses.shape[0]
        for i in range(n if n > 1 else 0):  # central differences, one-sided at the ends
            lo, hi = max(i - 1, 0), min(i + 1, n - 1)
            step = period_s if hi - lo == 1 else 2.0 * period_s
            for c in range(3):
                vel[i, c] = (poses[hi, c] - poses[lo, c]) / step
    for i in range(hist.shape[0]):
        for j in range(win.shape[0]):
            dx = hist[i, 0] - win[j, 0]
            dy = hist[i, 1] - win[j, 1]
            dz = hist[i, 2] - win[j, 2]
            c = math.sqrt(dx * dx + dy * dy + dz * dz)
            if rot_weight > 0:  # the vector part and |w| of conj(a) ⊗ b
                a0, a1, a2, a3 = hist[i, 3], hist[i, 4], hist[i, 5], hist[i, 6]
                b0, b1, b2, b3 = win[j, 3], win[j, 4], win[j, 5], win[j, 6]
                qw = a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3
                qx = a0 * b1 - a1 * b0 - a2 * b3 + a3 * b2
                qy = a0 * b2 + a1 * b3 - a2 * b0 - a3 * b1
                qz = a0 * b3 - a1 * b2 + a2 * b1 - a3 * b0
                c += rot_weight * (2.0 * math.atan2(math.sqrt(qx * qx + qy * qy + qz * qz), abs(qw)))
            if vel_weight > 0:
                ex = vel_hist[i, 0] - vel_win[j, 0]
                ey = vel_hist[i, 1] - vel_win[j, 1]
                ez = vel_hist[i, 2] - vel_win[j, 2]
                c += vel_weight * math.sqrt(ex * ex + ey * ey + ez * ez)
            out[i, j] = c


def _dtw_open_end(cost: np.ndarray, out: np.ndarray) -> None:
    """``out (M,)`` = ``D[K−1, :]`` of :func:`fp2.control.alignment.dtw_open_end` for ``cost (K, M)``,
    row by row: ``D_ij = P_j + min_{l ≤ j}(m_l − P_l)`` with ``m_l = c_il + min(D[i−1, l−1], D[i−1, l])``
    and the row's prefix sums ``P``."""
    m = cost.shape[1]
    for j in range(m):
        out[j] = cost[0, j]
    for i in range(1, cost.shape[0]):
        run = math.inf
        prefix = 0.0
        diag = math.inf  # D[i−1, j−1]
        for j in range(m):
            c = cost[i, j]
            mj = c + min(out[j], diag)
            diag = out[j]
            prefix += c
            run = min(run, mj - prefix)
            out[j] = prefix + run


def _pose_rates(
    q_ref: np.ndarray,
    r_ref: np.ndarray,
    y: np.ndarray,
    dy: np.ndarray,
    ddy: np.ndarray,
    rates: bool,
    quat: np.ndarray,
    ang_vel: np.ndarray,
    ang_acc: np.ndarray,
) -> None:
    """Orientation samples of a trajectory splined as rotation vectors relative to ``q_ref`` (4,).

    ``y``, ``dy``, ``ddy`` (T, 6): the spline and its derivatives (columns 3–5: the rotation vector r);
    ``quat (T, 4)`` ← ``q_ref ⊗ exp(r)``; with ``rates``, ``ang_vel``/``ang_acc (T, 3)`` ← ``r_ref`` (3, 3)
    times the angular velocity and acceleration of ``Exp(r(t))``. The formulas of
    :func:`fp2.control.quat.quat_exp`, :func:`~fp2.control.quat.quat_multiply` and
    :func:`~fp2.control.quat.rotvec_rates_to_angular`, written out per sample.
    """
    aw, ax, ay, az = q_ref[0], q_ref[1], q_ref[2], q_ref[3]
    for i in range(y.shape[0]):
        r0, r1, r2 = y[i, 3], y[i, 4], y[i, 5]
        theta = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        half = 0.5 * theta
        k = math.sin(half) / theta if theta > 1e-8 else 0.5 - theta * theta / 48.0
        bw, bx, by, bz = math.cos(half), r0 * k, r1 * k, r2 * k
        quat[i, 0] = aw * bw - ax * bx - ay * by - az * bz
        quat[i, 1] = aw * bx + ax * bw + ay * bz - az * by
        quat[i, 2] = aw * by - ax * bz + ay * bw + az * bx
        quat[i, 3] = aw * bz + ax * by - ay * bx + az * bw
        if not rates:
            continue
        t2 = theta * theta
        if theta < 0.1:  # series where the closed forms cancel (quat._SMALL)
            a = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
            b = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0
            da = -1.0 / 12.0 + t2 / 180.0 - t2 * t2 / 6720.0
            db = -1.0 / 60.0 + t2 / 1260.0 - t2 * t2 / 60480.0
        else:
            c, s_ = math.cos(theta), math.sin(theta)
            a = (1.0 - c) / theta**2
            b = (theta - s_) / theta**3
            da = (theta * s_ - 2.0 * (1.0 - c)) / theta**4
            db = ((1.0 - c) * theta - 3.0 * (theta - s_)) / theta**5
        v0, v1, v2 = dy[i, 3], dy[i, 4], dy[i, 5]
        u0, u1, u2 = ddy[i, 3], ddy[i, 4], ddy[i, 5]
        rv0, rv1, rv2 = r1 * v2 - r2 * v1, r2 * v0 - r0 * v2, r0 * v1 - r1 * v0  # r × ṙ
        rr0, rr1, rr2 = r1 * rv2 - r2 * rv1, r2 * rv0 - r0 * rv2, r0 * rv1 - r1 * rv0  # r × (r × ṙ)
        w0, w1, w2 = v0 + a * rv0 + b * rr0, v1 + a * rv1 + b * rr1, v2 + a * rv2 + b * rr2
        dot = r0 * v0 + r1 * v1 + r2 * v2  # θ θ̇
        ra0, ra1, ra2 = r1 * u2 - r2 * u1, r2 * u0 - r0 * u2, r0 * u1 - r1 * u0  # r × r̈
        rra0, rra1, rra2 = r1 * ra2 - r2 * ra1, r2 * ra0 - r0 * ra2, r0 * ra1 - r1 * ra0
        vv0, vv1, vv2 = v1 * rv2 - v2 * rv1, v2 * rv0 - v0 * rv2, v0 * rv1 - v1 * rv0  # ṙ × (r × ṙ)
        e0 = u0 + a * ra0 + b * rra0 + (da * dot) * rv0 + (db * dot) * rr0 + b * vv0
        e1 = u1 + a * ra1 + b * rra1 + (da * dot) * rv1 + (db * dot) * rr1 + b * vv1
        e2 = u2 + a * ra2 + b * rra2 + (da * dot) * rv2 + (db * dot) * rr2 + b * vv2
        for row in range(3):
            ang_vel[i, row] = w0 * r_ref[row, 0] + w1 * r_ref[row, 1] + w2 * r_ref[row, 2]
            ang_acc[i, row] = e0 * r_ref[row, 0] + e1 * r_ref[row, 1] + e2 * r_ref[row, 2]


def _relative_rotvecs(q_ref: np.ndarray, q: np.ndarray, out: np.ndarray) -> None:
    """``out (N, 3)`` ← ``log(q_ref⁻¹ ⊗ q_i)`` for unit quaternions ``q (N, 4)``, unwrapped across angle π
    (:func:`fp2.control.quat.quat_log` of the product and :func:`~fp2.control.quat.rotvec_unwrap`,
    written out per sample)."""
    aw, ax, ay, az = q_ref[0], -q_ref[1], -q_ref[2], -q_ref[3]
    big = False
    for i in range(q.shape[0]):
        bw, bx, by, bz = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        w = aw * bw - ax * bx - ay * by - az * bz
        x = aw * bx + ax * bw + ay * bz - az * by
        y = aw * by - ax * bz + ay * bw + az * bx
        z = aw * bz + ax * by - ay * bx + az * bw
        if w < 0:  # −q is the same rotation: the w ≥ 0 representative
            w, x, y, z = -w, -x, -y, -z
        s = math.sqrt(x * x + y * y + z * z)
        scale = 2.0 * math.atan2(s, w) / s if s > 1e-12 else 2.0 / max(w, 1e-12)
        out[i, 0], out[i, 1], out[i, 2] = x * scale, y * scale, z * scale
        if math.sqrt(out[i, 0] ** 2 + out[i, 1] ** 2 + out[i, 2] ** 2) >= 0.5 * math.pi:
            big = True
    if not big:
        return  # neighbours within π/2 of identity can never be a 2π wrap apart
    for i in range(1, q.shape[0]):
        th = math.sqrt(out[i, 0] ** 2 + out[i, 1] ** 2 + out[i, 2] ** 2)
        if th < 1e-9:
            continue
        proj = (out[i - 1, 0] * out[i, 0] + out[i - 1, 1] * out[i, 1] + out[i - 1, 2] * out[i, 2]) / th
        k = round((proj - th) / (2.0 * math.pi))  # half to even, as np.round
        if k != 0:
            f = (th + 2.0 * math.pi * k) / th
            out[i, 0], out[i, 1], out[i, 2] = out[i, 0] * f, out[i, 1] * f, out[i, 2] * f


def _slerp_rows(q0: np.ndarray, q1: np.ndarray, t: np.ndarray, out: np.ndarray) -> None:
    """``out (N, 4)``: :func:`fp2.control.quat.quat_slerp` of rows ``q0``, ``q1`` (N, 4) at ``t (N,)``."""
    for i in range(q0.shape[0]):
        d = q0[i, 0] * q1[i, 0] + q0[i, 1] * q1[i, 1] + q0[i, 2] * q1[i, 2] + q0[i, 3] * q1[i, 3]
        sign = -1.0 if d < 0 else 1.0
        d = abs(d)
        omega = math.acos(min(max(d, -1.0), 1.0))
        so = math.sin(omega)
        ti = t[i]
        if so < 1e-6:  # nearly identical: the linear blend is exact to O(ω²) and avoids 0/0
            w0, w1 = 1.0 - ti, ti
        else:
            w0, w1 = math.sin((1.0 - ti) * omega) / so, math.sin(ti * omega) / so
        acc = 0.0
        for c in range(4):
            v = w0 * q0[i, c] + w1 * (sign * q1[i, c])
            out[i, c] = v
            acc += v * v
        norm = math.sqrt(acc)
        for c in range(4):
            out[i, c] /= norm


def _noise_sigma(y: np.ndarray, out: np.ndarray) -> None:
    """``out (D,)``: the median absolute third difference of each column of ``y (N >= 4, D)``."""
    n = y.shape[0]
    d3 = np.empty(n - 3)
    for c in range(y.shape[1]):
        for i in range(n - 3):  # as np.diff(y, 3): three first differences
            a0 = y[i + 1, c] - y[i, c]
            a1 = y[i + 2, c] - y[i + 1, c]
            a2 = y[i + 3, c] - y[i + 2, c]
            d3[i] = abs((a2 - a1) - (a1 - a0))
        out[c] = np.median(d3)


def bspline_basis(u: np.ndarray, k: int, intervals: int) -> tuple[np.ndarray, np.ndarray]:
    """``(N, intervals + k)`` degree-``k`` basis values at ``u (N,)`` and ``(N,)`` the first non-zero
    column of each row (see :func:`_bspline_basis`)."""
    out = np.empty((len(u), intervals + k))
    first = np.empty(len(u), dtype=np.int64)
    compile_kernel(_bspline_basis)(np.ascontiguousarray(u, dtype=np.float64), k, intervals, out, first)
    return out, first


def fit_quintic_coefficients(
    b: np.ndarray,
    b_first: np.ndarray,
    data: np.ndarray,
    c_fix: np.ndarray,
    omega: np.ndarray,
    end_rows: np.ndarray,
    end_vals: np.ndarray,
    mu: np.ndarray,
    col_group: np.ndarray,
    allowed: np.ndarray,
    band: int,
) -> tuple[np.ndarray, int]:
    """``(coefficients (n, D), index of the chosen μ)`` of :func:`_fit_quintic`."""
    coef = np.empty((b.shape[1], data.shape[1]))
    c = np.ascontiguousarray
    idx = compile_kernel(_fit_quintic)(
        b, b_first, c(data), c(c_fix), c(omega), c(end_rows), c(end_vals), c(mu), c(col_group), c(allowed),
        band, coef,
    )  # fmt: skip
    return coef, int(idx)


def pair_costs(
    hist: np.ndarray, win: np.ndarray, period_s: float, rot_weight: float, vel_weight: float
) -> np.ndarray:
    """``(K, M)`` of :func:`_pair_costs` for ``hist (K, 7)``, ``win (M, 7)`` (unit quaternions);
    ``vel_weight`` 0 ignores the velocities."""
    out = np.empty((len(hist), len(win)))
    c = np.ascontiguousarray
    compile_kernel(_pair_costs)(c(hist), c(win), float(period_s), float(rot_weight), float(vel_weight), out)
    return out


def dtw_open_end(cost: np.ndarray) -> np.ndarray:
    """``(M,)`` of :func:`_dtw_open_end` for a ``(K, M)`` pair-cost matrix."""
    out = np.empty(cost.shape[1])
    compile_kernel(_dtw_open_end)(np.ascontiguousarray(cost, dtype=np.float64), out)
    return out


def pose_rates(
    q_ref: np.ndarray, r_ref: np.ndarray, y: np.ndarray, dy: np.ndarray | None, ddy: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """``(quat (T, 4), ang_vel (T, 3), ang_acc (T, 3))`` of :func:`_pose_rates`; without ``dy``/``ddy``
    only the quaternions (the rates None)."""
    n = len(y)
    quat = np.empty((n, 4))
    rates = dy is not None and ddy is not None
    w = np.empty((n, 3)) if rates else np.empty((0, 3))
    a = np.empty((n, 3)) if rates else np.empty((0, 3))
    c = np.ascontiguousarray
    y = c(y)
    compile_kernel(_pose_rates)(
        c(q_ref), c(r_ref), y, c(dy) if rates else y, c(ddy) if rates else y, rates, quat, w, a
    )
    return quat, (w if rates else None), (a if rates else None)


def relative_rotvecs(q_ref: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``(N, 3)`` of :func:`_relative_rotvecs`."""
    out = np.empty((len(q), 3))
    compile_kernel(_relative_rotvecs)(np.ascontiguousarray(q_ref), np.ascontiguousarray(q), out)
    return out


def slerp_rows(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``(N, 4)`` of :func:`_slerp_rows`."""
    out = np.empty((len(q0), 4))
    c = np.ascontiguousarray
    compile_kernel(_slerp_rows)(c(q0, dtype=np.float64), c(q1, dtype=np.float64), c(t, dtype=np.float64), out)
    return out


def median_abs_third_difference(y: np.ndarray) -> np.ndarray:
    """``(D,)`` of :func:`_noise_sigma` for ``y (N >= 4, D)``."""
    out = np.empty(y.shape[1])
    compile_kernel(_noise_sigma)(np.ascontiguousarray(y, dtype=np.float64), out)
    return out


__all__ = [
    "bspline_basis",
    "dtw_open_end",
    "fit_quintic_coefficients",
    "median_abs_third_difference",
    "pair_costs",
    "pose_rates",
    "relative_rotvecs",
    "slerp_rows",
]

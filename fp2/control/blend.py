"""Blending a new chunk into the committed reference, so that a disagreeing chunk is approached smoothly.

Consecutive RFM chunks disagree by millimetres. Switching to the new chunk at once (even C² from the
commanded state) makes the spline cover that offset within one waypoint period: an overshoot and a speed
swing. :func:`blend_onto_committed` instead merges the two over the new chunk's first ``window_s`` — the
guided overlap of real-time chunking, a per-waypoint temporal ensemble of two chunks: waypoint j, due at
``τ_j`` from now, becomes

    w̃_j = (1 − α_j) · committed(τ_j) + α_j · w_j,   α_j = smoothstep(τ_j / window)

(``smoothstep(x) = 10x³ − 15x⁴ + 6x⁵`` on [0, 1], 1 beyond; positions linearly, orientations by slerp),
where ``committed(τ)`` is the current reference trajectory. Every blended waypoint lies between the two
chunks, so the fit through them cannot leave their envelope by more than its own smoothing, and the
offset is taken up over the whole window at a speed of at most ``1.875 · offset / window``. The window
shrinks to the chunk's remaining span (its last waypoint is always the new chunk's), and waypoints past
the committed trajectory's end are not blended (it only holds its last pose there).
"""

from __future__ import annotations

import numpy as np

from fp2.control.retime_kernels import slerp_rows
from fp2.control.spline import QuinticTrajectory


def smoothstep(x: np.ndarray) -> np.ndarray:
    """Quintic smoothstep, C² at both ends: 0 at x ≤ 0, 1 at x ≥ 1."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x**2)


def blend_onto_committed(
    waypoints: np.ndarray,
    times_s: np.ndarray,
    committed: QuinticTrajectory,
    committed_clock_s: float,
    window_s: float,
) -> np.ndarray:
    """``(N, 7|8)`` waypoints blended into ``committed`` (see the module docstring).

    Args:
        waypoints: ``(N, 7|8)`` the new chunk's kept TCP poses (x, y, z, qw, qx, qy, qz[, gripper]),
            base frame.
        times_s: ``(N,)`` when each is due, from now (s).
        committed: the reference trajectory being executed; its time ``committed_clock_s`` is now.
        window_s: blend window (s); 0 returns the waypoints unchanged.
    """
    w = np.asarray(waypoints, dtype=np.float64)
    tau = np.asarray(times_s, dtype=np.float64)
    if tau.shape != (len(w),):
        raise ValueError(f"times_s: expected ({len(w)},) times for the waypoints, got {tau.shape}")
    if window_s <= 0 or len(w) == 0:
        return w.copy()
    alpha = smoothstep(tau / min(window_s, float(tau[-1]) if tau[-1] > 0 else window_s))
    alpha[committed_clock_s + tau > committed.duration_s] = 1.0
    old = committed.poses(committed_clock_s + tau)
    out = w.copy()
    out[:, :3] = (1.0 - alpha)[:, None] * old[:, :3] + alpha[:, None] * w[:, :3]
    out[:, 3:7] = slerp_rows(old[:, 3:], w[:, 3:7], alpha)
    return out


__all__ = ["blend_onto_committed", "smoothstep"]

"""Quintic re-timing of an aligned chunk: C²-continuous position and orientation, also across chunks.

A degree-5 interpolating B-spline (``scipy.interpolate.make_interp_spline(k=5)``) goes through the
knots ``[start state, waypoint 0, waypoint 1, …]``. Its four boundary conditions are

* start: velocity and acceleration of the current commanded motion (:class:`MotionState`), so a new
  chunk continues the old one with continuous position, velocity and acceleration;
* end (``SplineConfig.end_condition``): ``"natural"`` (3rd and 4th derivative zero: the end velocity is
  free, as in a natural spline), ``"extrapolate"`` (end velocity = slope of the last two waypoints,
  zero acceleration) or ``"stop"`` (zero end velocity and acceleration — the old behaviour, which slows
  the arm at every chunk boundary; kept for comparison).

With ``SplineConfig.fit_tolerance_mm > 0`` the spline is not an interpolant but the smoothing fit of
:func:`fp2.control.spline_fit.fit_quintic`: the same start conditions hold exactly (C² from the commanded
state), and the waypoints are approximated within an RMS deviation of ``fit_tolerance_mm`` (position) and
``fit_tolerance_deg`` (rotation), so i.i.d. waypoint noise is averaged out instead of amplified.

Orientation lives on SO(3): waypoint quaternions are hemisphere-aligned and written as rotation
vectors ``r_i = log(q_ref⁻¹ ⊗ q_i)`` relative to ``q_ref`` = the start orientation (unwrapped across
angle π), splined with the positions, and mapped back by ``q(t) = q_ref ⊗ exp(r(t))``. The angular
velocity in the base frame is ``ω = R_ref J_l(r) ṙ``; since ``r(0) = 0`` and ``J_l(0) = I``, the start
conditions are simply ``ṙ(0) = R_refᵀ ω₀``, ``r̈(0) = R_refᵀ α₀``, which makes ω and α continuous at a
chunk switch too. The gripper is interpolated linearly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline

from fp2.control.frames import quat_to_mat
from fp2.control.quat import quat_align_hemisphere, quat_normalize
from fp2.control.retime_kernels import pose_rates, relative_rotvecs
from fp2.control.spline_fit import fit_quintic

EndCondition = Literal["natural", "extrapolate", "stop"]
MIN_FIT_WAYPOINTS = 4
"""Fewer waypoints than this are interpolated even when a fit tolerance is set."""


@dataclass(frozen=True)
class SplineConfig:
    """Re-timing settings.

    Attributes:
        rate_hz: control-reference rate used by :meth:`QuinticTrajectory.sample_grid` by default.
        end_condition: boundary condition at the chunk's last waypoint (see the module docstring).
        min_first_gap_fraction: a first waypoint due sooner than this fraction of the chunk period is
            dropped (the start state already stands for "now"; a tiny first interval would demand a
            large acceleration).
        fit_tolerance_mm: RMS distance (mm) the fitted path may keep from the waypoints; 0 interpolates
            them (the spline passes through every waypoint).
        fit_tolerance_deg: the same for the orientation (degrees), used when ``fit_tolerance_mm > 0``.
        fit_smoothing_s: the fit's strongest smoothing, as a time scale (s): noise faster than it is
            averaged out as long as the tolerance allows.
        blend_window_s: a new chunk is blended into the committed reference over its first
            ``blend_window_s`` (:func:`fp2.control.blend.blend_onto_committed`); 0 switches at once.
    """

    rate_hz: float = 50.0
    end_condition: EndCondition = "natural"
    min_first_gap_fraction: float = 0.3
    fit_tolerance_mm: float = 0.0
    fit_tolerance_deg: float = 0.5
    fit_smoothing_s: float = 0.3
    blend_window_s: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"SplineConfig.rate_hz={self.rate_hz}: expected > 0")
        if self.end_condition not in ("natural", "extrapolate", "stop"):
            raise ValueError(
                f"SplineConfig.end_condition={self.end_condition!r}: expected natural|extrapolate|stop"
            )
        if not 0 <= self.min_first_gap_fraction < 1:
            raise ValueError(
                f"SplineConfig.min_first_gap_fraction={self.min_first_gap_fraction}: expected [0, 1)"
            )
        for name in ("fit_tolerance_mm", "blend_window_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"SplineConfig.{name}={v}: expected a finite value >= 0")
        for name in ("fit_tolerance_deg", "fit_smoothing_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"SplineConfig.{name}={v}: expected a finite value > 0")


def _vec(x: np.ndarray | None, n: int, name: str) -> np.ndarray:
    if x is None:
        return np.zeros(n)
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected ({n},) finite values, got {np.asarray(x)!r}")
    return a


@dataclass(frozen=True)
class MotionState:
    """Commanded TCP motion at one instant, base frame: where a new chunk's spline starts.

    Attributes:
        pos: (3,) m. quat: (4,) wxyz. vel: (3,) m/s. ang_vel: (3,) rad/s. acc: (3,) m/s².
        ang_acc: (3,) rad/s². gripper: command in the chunk's units, or None.
    """

    pos: np.ndarray
    quat: np.ndarray
    vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ang_vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acc: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ang_acc: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gripper: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos", _vec(self.pos, 3, "MotionState.pos"))
        object.__setattr__(self, "quat", quat_normalize(_vec(self.quat, 4, "MotionState.quat")))
        for name in ("vel", "ang_vel", "acc", "ang_acc"):
            object.__setattr__(self, name, _vec(getattr(self, name), 3, f"MotionState.{name}"))


class TrajectorySample(NamedTuple):
    """One sample: pos (3,) m, quat (4,) wxyz, vel (3,) m/s, ang_vel (3,) rad/s, acc (3,) m/s²; base frame."""

    pos: np.ndarray
    quat: np.ndarray
    vel: np.ndarray
    ang_vel: np.ndarray
    acc: np.ndarray


@dataclass(frozen=True)
class TrajectoryGrid:
    """Samples at ``t_s`` (T,): pos/vel/acc/ang_vel/ang_acc (T, 3), quat (T, 4), gripper (T,) or None."""

    t_s: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    vel: np.ndarray
    ang_vel: np.ndarray
    acc: np.ndarray
    ang_acc: np.ndarray
    gripper: np.ndarray | None


class QuinticTrajectory:
    """Quintic spline through knots at ``times_s`` (N,) starting at 0; see the module docstring.

    Args:
        times_s: (N,) strictly increasing knot times, ``times_s[0] == 0``.
        positions: (N, 3) m. quats: (N, 4) wxyz (any signs). gripper: (N,) or None.
        start: velocity/acceleration at t = 0 (its pos/quat are ignored: knot 0 is the start);
            None for natural start conditions.
        end_condition: "natural" | "extrapolate" | "stop".
        rate_hz: default rate of :meth:`sample_grid`.
        fit_tolerance_m, fit_tolerance_rad, fit_smoothing_s: > 0: fit knots 1… (RMS position / rotation
            deviation, strongest smoothing time scale) instead of interpolating them, when there are at
            least ``MIN_FIT_WAYPOINTS`` of them; knot 0 stays exact.
    """

    def __init__(
        self,
        times_s: np.ndarray,
        positions: np.ndarray,
        quats: np.ndarray,
        *,
        start: MotionState | None = None,
        gripper: np.ndarray | None = None,
        end_condition: EndCondition = "natural",
        rate_hz: float = 50.0,
        fit_tolerance_m: float = 0.0,
        fit_tolerance_rad: float = 0.0,
        fit_smoothing_s: float = 0.3,
    ) -> None:
        t = np.asarray(times_s, dtype=np.float64)
        p = np.asarray(positions, dtype=np.float64)
        q = np.asarray(quats, dtype=np.float64)
        n = len(t)
        if t.ndim != 1 or n == 0 or p.shape != (n, 3) or q.shape != (n, 4):
            raise ValueError(
                f"QuinticTrajectory: expected times (N,), positions (N, 3), quats (N, 4); "
                f"got {t.shape}, {p.shape}, {q.shape}"
            )
        if abs(t[0]) > 1e-12 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t)):
            raise ValueError(f"QuinticTrajectory: times_s must start at 0 and increase strictly, got {t}")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
            raise ValueError("QuinticTrajectory: positions/quats contain NaN or Inf")
        q = quat_align_hemisphere(quat_normalize(q))
        self.times_s = t
        self.rate_hz = float(rate_hz)
        self.duration_s = float(t[-1])
        self.q_ref = q[0].copy()
        self.r_ref = quat_to_mat(self.q_ref)  # (3, 3) reference → base
        rot = relative_rotvecs(self.q_ref, q)  # log(q_ref⁻¹ ⊗ q), unwrapped
        y = np.concatenate([p, rot], axis=1)  # (N, 6): position and relative rotation vector
        self._gripper = None if gripper is None else np.asarray(gripper, dtype=np.float64).reshape(n)
        self._end_pos = p[-1].copy()
        self._end_quat = q[-1].copy()
        if n == 1:
            self._spline: BSpline | None = None  # a single knot: hold it
            return
        if start is None:
            left = [(3, np.zeros(6)), (4, np.zeros(6))]
        else:
            left = [
                (1, np.concatenate([start.vel, self.r_ref.T @ start.ang_vel])),
                (2, np.concatenate([start.acc, self.r_ref.T @ start.ang_acc])),
            ]
        if end_condition == "natural":
            right = [(3, np.zeros(6)), (4, np.zeros(6))]
        elif end_condition == "extrapolate":
            right = [(1, (y[-1] - y[-2]) / (t[-1] - t[-2])), (2, np.zeros(6))]
        elif end_condition == "stop":
            right = [(1, np.zeros(6)), (2, np.zeros(6))]
        else:
            raise ValueError(f"end_condition={end_condition!r}: expected natural|extrapolate|stop")
        if fit_tolerance_m > 0 and not fit_tolerance_rad > 0:
            raise ValueError(f"fit_tolerance_rad={fit_tolerance_rad}: expected > 0 with a position tolerance")
        if fit_tolerance_m > 0 and n - 1 >= MIN_FIT_WAYPOINTS:
            tols = (fit_tolerance_m, fit_tolerance_rad, fit_smoothing_s)
            self._spline = self._fit(t, y, start is not None, left, right, tols)
            end = self._spline(np.array([self.duration_s]))
            self._end_pos = end[0, :3].copy()
            self._end_quat = pose_rates(self.q_ref, self.r_ref, end, None, None)[0][0]
        else:
            self._spline = make_interp_spline(t, y, k=5, bc_type=(left, right))

    @staticmethod
    def _fit(
        t: np.ndarray,
        y: np.ndarray,
        has_start: bool,
        left: list[tuple[int, np.ndarray]],
        right: list[tuple[int, np.ndarray]],
        tols: tuple[float, float, float],
    ) -> BSpline:
        """The smoothing fit: knot 0 and the start derivatives exact, knots 1… fitted."""
        start = np.stack([y[0], left[0][1], left[1][1]]) if has_start else None
        t_data, y_data = (t[1:], y[1:]) if has_start else (t, y)  # natural start: every knot is data
        return fit_quintic(
            t_data,
            y_data,
            start=start,
            end=right if right[0][0] == 1 else [],  # "natural" is the fit's own free end
            groups=((slice(0, 3), tols[0]), (slice(3, 6), tols[1])),
            knot_spacing_s=float(np.median(np.diff(t_data))),
            smoothing_s=tols[2],
        )

    def sample_many(self, t_s: np.ndarray) -> TrajectoryGrid:
        """Sample at ``t_s`` (T,), clamped to [0, duration]; past the end the last knot is held, v = a = 0."""
        t_in = np.asarray(t_s, dtype=np.float64).reshape(-1)
        tc = np.clip(t_in, 0.0, self.duration_s)
        m = len(tc)
        grip = None if self._gripper is None else np.interp(tc, self.times_s, self._gripper)
        if self._spline is None:
            z = np.zeros((m, 3))
            return TrajectoryGrid(
                t_in, np.tile(self._end_pos, (m, 1)), np.tile(self._end_quat, (m, 1)), z, z.copy(), z.copy(),
                z.copy(), grip,
            )  # fmt: skip
        y = self._spline(tc)
        dy = self._spline(tc, 1)
        ddy = self._spline(tc, 2)
        past = t_in > self.duration_s
        if past.any():  # holding the end pose: no motion
            dy[past] = 0.0
            ddy[past] = 0.0
        quat, ang_vel, ang_acc = pose_rates(self.q_ref, self.r_ref, y, dy, ddy)
        return TrajectoryGrid(t_in, y[:, :3], quat, dy[:, :3], ang_vel, ddy[:, :3], ang_acc, grip)

    def poses(self, t_s: np.ndarray) -> np.ndarray:
        """``(T, 7)`` positions and quaternions alone at ``t_s`` (T,), clamped as in :meth:`sample_many`."""
        tc = np.clip(np.asarray(t_s, dtype=np.float64).reshape(-1), 0.0, self.duration_s)
        if self._spline is None:
            return np.tile(np.concatenate([self._end_pos, self._end_quat]), (len(tc), 1))
        y = self._spline(tc)
        return np.concatenate([y[:, :3], pose_rates(self.q_ref, self.r_ref, y, None, None)[0]], axis=1)

    def sample(self, t_s: float) -> TrajectorySample:
        """``(pos (3,), quat (4,), vel (3,), ang_vel (3,), acc (3,))`` at time ``t_s`` (s since the start)."""
        g = self.sample_many(np.array([t_s]))
        return TrajectorySample(g.pos[0], g.quat[0], g.vel[0], g.ang_vel[0], g.acc[0])

    def state(self, t_s: float) -> MotionState:
        """Full commanded state at ``t_s``: pass it as ``start`` of the next chunk's :func:`retime_chunk`."""
        g = self.sample_many(np.array([t_s]))
        grip = None if g.gripper is None else float(g.gripper[0])
        return MotionState(g.pos[0], g.quat[0], g.vel[0], g.ang_vel[0], g.acc[0], g.ang_acc[0], grip)

    def gripper(self, t_s: float) -> float | None:
        """Linearly interpolated gripper command at ``t_s`` (None when the chunk has no gripper column)."""
        if self._gripper is None:
            return None
        return float(np.interp(min(max(t_s, 0.0), self.duration_s), self.times_s, self._gripper))

    def sample_grid(self, rate_hz: float | None = None) -> TrajectoryGrid:
        """Samples at ``0, 1/rate_hz, …`` up to the duration (inclusive); default rate ``self.rate_hz``."""
        rate_hz = self.rate_hz if rate_hz is None else float(rate_hz)
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz={rate_hz}: expected > 0")
        n = math.floor(self.duration_s * rate_hz + 1e-9) + 1
        return self.sample_many(np.arange(n) / rate_hz)


def retime_chunk(
    waypoints: np.ndarray,
    waypoint_period_s: float,
    *,
    first_waypoint_delay_s: float = 0.0,
    start: MotionState | None = None,
    config: SplineConfig | None = None,
) -> QuinticTrajectory:
    """Fit the quintic trajectory of an aligned chunk.

    Args:
        waypoints: ``(N, 7|8)`` TCP poses (x, y, z, qw, qx, qy, qz[, gripper]), base frame, e.g.
            :attr:`AlignmentResult.aligned_chunk`.
        waypoint_period_s: time between waypoints.
        first_waypoint_delay_s: when ``waypoints[0]`` is due, from now (``AlignmentResult.
            first_waypoint_delay_s``); ignored without ``start`` (the first waypoint is then "now").
        start: the current commanded (or measured) motion; the trajectory starts there (t = 0). Without
            it the trajectory starts at ``waypoints[0]`` with natural start conditions.
        config: end condition, first-gap rule and fit tolerance (blending is the caller's, see
            :func:`fp2.control.blend.blend_onto_committed`).
    """
    cfg = config or SplineConfig()
    w = np.asarray(waypoints, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] not in (7, 8) or len(w) == 0 or not np.all(np.isfinite(w)):
        raise ValueError(
            f"waypoints: expected finite (N, 7|8) poses (x, y, z, qw, qx, qy, qz[, gripper]), got {w.shape}"
        )
    if not (math.isfinite(waypoint_period_s) and waypoint_period_s > 0):
        raise ValueError(f"waypoint_period_s={waypoint_period_s}: expected > 0")
    if not (math.isfinite(first_waypoint_delay_s) and first_waypoint_delay_s >= 0):
        raise ValueError(f"first_waypoint_delay_s={first_waypoint_delay_s}: expected >= 0")
    has_grip = w.shape[1] == 8
    settings = {
        "end_condition": cfg.end_condition,
        "rate_hz": cfg.rate_hz,
        "fit_tolerance_m": cfg.fit_tolerance_mm * 1e-3,
        "fit_tolerance_rad": math.radians(cfg.fit_tolerance_deg),
        "fit_smoothing_s": cfg.fit_smoothing_s,
    }
    if start is None:
        times = np.arange(len(w)) * waypoint_period_s
        grip = w[:, 7] if has_grip else None
        return QuinticTrajectory(times, w[:, :3], w[:, 3:7], gripper=grip, **settings)
    times = first_waypoint_delay_s + np.arange(len(w)) * waypoint_period_s
    keep = times >= max(cfg.min_first_gap_fraction * waypoint_period_s, 1e-6)  # knot 0 is the start state
    if not keep.any():  # a single waypoint that is due now: still move to it, one period from now
        keep[-1] = True
        times[-1] = waypoint_period_s
    w, times = w[keep], times[keep]
    t = np.concatenate([[0.0], times])
    pos = np.concatenate([start.pos[None], w[:, :3]])
    quat = np.concatenate([start.quat[None], w[:, 3:7]])
    grip = None
    if has_grip:
        g0 = start.gripper if start.gripper is not None else float(w[0, 7])
        grip = np.concatenate([[g0], w[:, 7]])
    return QuinticTrajectory(t, pos, quat, start=start, gripper=grip, **settings)

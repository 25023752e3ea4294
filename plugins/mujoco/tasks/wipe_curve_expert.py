"""Wipe Curve's geometry (a horizontal cylinder section) and its scripted force-feedback expert.

:class:`ArcSurface` describes the curved surface: a cylinder of radius ``radius_m`` whose axis is horizontal,
passes through ``axis_center_m`` and is turned by ``yaw_rad`` about the world z axis. Its body frame has x
along the wiping direction at the top, y along the axis and z up; a surface point at arc coordinate ``s``
(m, measured from the top along +x) and axial offset ``a`` is ``c + R_b (R sin θ, a, R cos θ)``, θ = s / R.

The expert honours FP2's decomposition (:mod:`fp2_plugins.mujoco.regulation`): its reference motion is
:class:`WipePlan`, a function of :class:`WipeVisibleWorld` (the *nominal* surface, the path, the start pose)
and time only; the millimetres of height, radius and position the cameras cannot see go through (Σ, S, Ŵ)
from :class:`WipeRegulator`, which reads only measurements, time and the visible world.

:class:`WipePlan` (reference): minimum-jerk to a point ``hover_m`` above the path start, tool along the
normal; down along the normal (fast to ``slow_zone_m``, then slowly) to the nominal surface; a wait there
long enough to find the true surface and press; the wipe along the nominal arc *at the nominal height*
with the orientation following its normal; a lift along the normal; hold. Replayed with S = 0 it presses
with 1000 N/m × the unseen height error (≤ 4 N, below the 5 N band) or loses contact.

:class:`WipeRegulator` (phases :data:`PHASES`): ``approach`` and ``descend`` in position mode until the
F/T reads contact (or the plan's descent has ended: the surface is lower than nominal); ``press``
(Σ = TCP frame, so Σ z is the contact normal the reference orientation sets, S = fz, Ŵ ramps to the wiping
force) and ``wipe`` (same Σ/S, Ŵ = the wiping force) while the plan waits and wipes, so the normal
position error — the unseen height — never becomes force; ``lift`` (position mode, as the plan lifts) and
``done``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fp2.control.frames import axis_angle_to_quat, mat_to_quat, quat_error, quat_mul
from fp2_plugins.mujoco.regulation import Measurement, Regulation

PHASES: tuple[str, ...] = ("approach", "descend", "press", "wipe", "lift", "done")
# TCP frame at the top of the surface: x along the wiping direction, z into the surface (pointing down).
_TCP_AT_TOP = np.diag([1.0, -1.0, -1.0])
_FORCE_Z = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


def rot_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass(frozen=True)
class ArcSurface:
    """A horizontal cylinder section: axis centre (3,) m (world), yaw about z (rad), radius (m)."""

    axis_center_m: tuple[float, float, float]
    yaw_rad: float
    radius_m: float

    def __post_init__(self) -> None:
        if not self.radius_m > 0:
            raise ValueError(f"ArcSurface.radius_m={self.radius_m}: expected > 0")

    @property
    def rot(self) -> np.ndarray:
        """(3, 3) body → world rotation (x: wiping direction at the top, y: axis, z: up)."""
        return rot_z(self.yaw_rad)

    def angle(self, s_m: float) -> float:
        return s_m / self.radius_m

    def normal(self, s_m: float) -> np.ndarray:
        """(3,) outward unit normal (world) at arc coordinate ``s_m``."""
        th = self.angle(s_m)
        return self.rot @ np.array([math.sin(th), 0.0, math.cos(th)])

    def point(self, s_m: float, axial_m: float = 0.0, height_m: float = 0.0) -> np.ndarray:
        """(3,) world point at arc coordinate ``s_m``, axial offset ``axial_m``, ``height_m`` above it."""
        th = self.angle(s_m)
        r = self.radius_m + height_m
        local = np.array([r * math.sin(th), axial_m, r * math.cos(th)])
        return np.asarray(self.axis_center_m) + self.rot @ local

    def tcp_rot(self, s_m: float) -> np.ndarray:
        """(3, 3) TCP orientation with z into the surface along −normal and x along the wiping tangent."""
        return self.rot @ rot_y(self.angle(s_m)) @ _TCP_AT_TOP

    def tcp_pose(self, s_m: float, height_m: float = 0.0) -> np.ndarray:
        """(7,) TCP pose on the arc (``height_m`` above the surface along the normal)."""
        return np.concatenate([self.point(s_m, 0.0, height_m), mat_to_quat(self.tcp_rot(s_m))])

    def project(self, p_world: np.ndarray) -> tuple[float, float, float]:
        """``(s_m, axial_m, height_m)`` of a world point: arc coordinate, axial offset, height above."""
        local = self.rot.T @ (np.asarray(p_world, dtype=np.float64) - np.asarray(self.axis_center_m))
        th = math.atan2(local[0], local[2])
        return th * self.radius_m, float(local[1]), math.hypot(local[0], local[2]) - self.radius_m


@dataclass(frozen=True)
class WipeExpertConfig:
    """Speeds, times and forces of :class:`WipePlan` and :class:`WipeRegulator` (SI units)."""

    force_n: float = 10.0  # wiping force along the contact normal (robot on surface)
    wipe_speed_mps: float = 0.08  # tangential reference speed along the arc
    approach_speed_mps: float = 0.15
    approach_rate_radps: float = 1.0
    approach_min_s: float = 0.5
    hover_m: float = 0.03  # approach point above the nominal surface
    descend_fast_mps: float = 0.05  # descent speed down to slow_zone_m above the nominal surface
    slow_zone_m: float = 0.008  # the unseen height deviation is a few mm: go slowly from here on
    descend_speed_mps: float = 0.015
    contact_n: float = 2.0  # F/T normal force that counts as touch-down
    find_s: float = 0.35  # the plan waits at the nominal surface this long for the true one (± 4 mm) ...
    press_ramp_s: float = 0.15  # ... and this long for the press to ramp ...
    press_settle_s: float = 0.25  # ... and settle before the wipe starts
    path_margin_m: float = 0.015  # wipe this far beyond the first and last region
    lift_m: float = 0.04
    lift_s: float = 0.5


def _min_jerk(tau: float) -> float:
    t = min(max(tau, 0.0), 1.0)
    return t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)


@dataclass(frozen=True)
class WipeVisibleWorld:
    """What the cameras show: the nominal surface, the wiping path (arc coordinates, m) of the regions, the
    start pose (7,) and the control period (s). None of the unobservable deviations."""

    surface: ArcSurface
    path_m: tuple[float, float]
    start_pose: tuple[float, ...]
    dt_s: float


class WipePlan:
    """The camera-only reference: ``pose(t_s)`` (7,) TCP pose at time ``t_s`` (see the module docstring).

    Its phase boundaries (s since the episode start) are ``approach_s``, ``descend_end_s``,
    ``wipe_start_s``, ``wipe_end_s`` and ``lift_end_s``."""

    def __init__(self, config: WipeExpertConfig, world: WipeVisibleWorld) -> None:
        c = self.cfg = config
        self.surface = world.surface
        self.s_start = world.path_m[0] - c.path_margin_m
        self.s_end = world.path_m[1] + c.path_margin_m
        self._from = np.asarray(world.start_pose, dtype=np.float64)
        self._hover = self.surface.tcp_pose(self.s_start, c.hover_m)
        dist = float(np.linalg.norm(self._hover[:3] - self._from[:3]))
        self._turn = quat_error(self._hover[3:], self._from[3:])
        angle = float(np.linalg.norm(self._turn))
        self.approach_s = max(c.approach_min_s, dist / c.approach_speed_mps, angle / c.approach_rate_radps)
        self._fast_s = max(c.hover_m - c.slow_zone_m, 0.0) / c.descend_fast_mps
        slow_s = min(c.hover_m, c.slow_zone_m) / c.descend_speed_mps
        self.descend_end_s = self.approach_s + self._fast_s + slow_s
        self.wipe_start_s = self.descend_end_s + c.find_s + c.press_ramp_s + c.press_settle_s
        self.wipe_end_s = self.wipe_start_s + (self.s_end - self.s_start) / c.wipe_speed_mps
        self.lift_end_s = self.wipe_end_s + c.lift_s
        self._lift_from = self.surface.tcp_pose(self.s_end)

    def pose(self, t_s: float) -> np.ndarray:
        c, surf = self.cfg, self.surface
        if t_s < self.approach_s:
            tau = _min_jerk(t_s / self.approach_s)
            angle = float(np.linalg.norm(self._turn))
            quat = (
                self._from[3:]
                if angle < 1e-9
                else quat_mul(axis_angle_to_quat(self._turn, tau * angle), self._from[3:])
            )
            return np.concatenate([self._from[:3] + tau * (self._hover[:3] - self._from[:3]), quat])
        if t_s < self.wipe_start_s:  # down along the normal to the nominal surface, then wait there
            t = t_s - self.approach_s
            if t <= self._fast_s:
                height = c.hover_m - c.descend_fast_mps * t
            else:
                height = max(min(c.hover_m, c.slow_zone_m) - c.descend_speed_mps * (t - self._fast_s), 0.0)
            return surf.tcp_pose(self.s_start, height)
        if t_s < self.wipe_end_s:  # along the nominal arc at the nominal height
            return surf.tcp_pose(min(self.s_start + c.wipe_speed_mps * (t_s - self.wipe_start_s), self.s_end))
        tau = _min_jerk((t_s - self.wipe_end_s) / c.lift_s)
        lift = self._lift_from[:3] + tau * c.lift_m * surf.normal(self.s_end)
        return np.concatenate([lift, self._lift_from[3:]])


class WipeRegulator:
    """Feedback-only (Σ, S, Ŵ) for Wipe Curve: ``act(measurement, reference_pose)`` once per 50 Hz step.

    Built from :class:`WipeVisibleWorld` alone; it reads the measured wrench and time, never the true
    surface."""

    def __init__(self, config: WipeExpertConfig, world: WipeVisibleWorld) -> None:
        self.cfg = config
        self.dt_s = float(world.dt_s)
        plan = WipePlan(config, world)
        self._ends = (
            plan.approach_s,
            plan.descend_end_s,
            plan.wipe_start_s,
            plan.wipe_end_s,
            plan.lift_end_s,
        )
        self.phase = 0
        self._press_s = 0.0  # time since touch-down
        self._force_at_switch = 0.0

    @property
    def phase_name(self) -> str:
        return PHASES[self.phase]

    def act(self, m: Measurement, reference_pose: np.ndarray) -> Regulation:
        c = self.cfg
        t = m.time_s
        approach_end, descend_end, wipe_start, wipe_end, lift_end = self._ends
        fz = float(m.wrench_tcp[2])
        if self.phase == 0 and t >= approach_end:
            self.phase = 1
        if self.phase == 1 and (fz > c.contact_n or t >= descend_end):
            self.phase = 2
            self._force_at_switch = max(fz, 0.0)
        if self.phase == 2 and t >= wipe_start:
            self.phase = 3
        if self.phase == 3 and t >= wipe_end:
            self.phase = 4
        if self.phase == 4 and t >= lift_end:
            self.phase = 5
        if self.phase == 2:  # press: ramp the normal force up
            self._press_s += self.dt_s
            ramp = min(self._press_s / c.press_ramp_s, 1.0)
            return _press(self._force_at_switch + ramp * (c.force_n - self._force_at_switch))
        if self.phase == 3:
            return _press(c.force_n)
        return Regulation.position()


def _press(force_n: float) -> Regulation:
    """Σ = TCP frame (its z is the nominal contact normal the reference orientation sets), S = fz, Ŵ_z."""
    return Regulation(np.eye(3), _FORCE_Z.copy(), force_n * _FORCE_Z)

"""The scripted Insert-EV-Charger expert: a camera-only plan plus a feedback-only regulator.

It honours FP2's decomposition (:mod:`fp2_plugins.mujoco.regulation`): the reference motion is
:class:`EVPlan`, a function of :class:`EVVisibleWorld` (nominal socket pose, start pose) and time only; the
unobservable millimetres of socket offset and the unknown detent, sleeve and bore friction are handled by
:class:`EVRegulator`'s (Σ, S, Ŵ), which reads only measurements, time and the visible world.

:class:`EVPlan` (reference): ``approach`` — from the start pose, straight to a point ``expert_standoff_m``
in front of the *nominal* mouth at ``expert_approach_speed_mps``, turning onto the socket axis at
``expert_rotation_rate_radps``; a ``expert_settle_s`` wait; ``enter`` — along the nominal axis at
``expert_enter_speed_mps`` to ``expert_enter_beyond_m`` past the nominal seat depth, then hold there.
Replayed with S = 0, impedance presses 1000 N/m × (that overshoot + the latch travel ± the unseen depth
offset) ≈ 9–17 N on a ≥ 28 N detent: it stalls at the latch ("insufficient_force").

:class:`EVRegulator` (phases :data:`PHASES`):

0. ``approach`` — position mode until the plan's enter starts.
1. ``enter`` — position mode until the F/T feels ``expert_contact_force_n`` along the nominal socket axis
   (chamfer or sleeve), or the plan's enter has ended.
2. ``push`` — force mode along the socket axis: Σ z = socket axis (in the TCP frame), S = (1, 1, 1, 0, 0, 0)
   with Ŵ = (0, 0, F, 0, 0, 0): F ramps from ``expert_push_start_n`` at ``expert_push_rate_nps`` up to
   ``expert_push_max_n`` (above any detent); x and y are force axes at 0 N (compliant: the chamfer and bore
   centre the plug); orientation stays in position mode, aligned with the axis. Wedged on the chamfer
   (at ``expert_push_max_n`` and no progress for ``expert_stall_s``), it eases off to
   ``expert_push_start_n`` and circles the plug with a lateral ``expert_wiggle_force_n`` until it moves
   on (Ŵ then has x/y components), then ramps again — as a teleoperator wiggles a stuck plug.
3. ``hold`` — seated, felt from proprioception alone: since the push passed
   ``expert_seat_break_frac`` × the nominal detent (above any sleeve friction, below any detent) the plug
   got at least ``expert_seat_jump_frac`` × the latch travel deeper, and it now rests (no axial progress
   for ``expert_seat_still_s``) under the full ``expert_push_max_n``, which no detent withstands: the latch
   clicked and the plug is at its stop. Then keep pressing with ``expert_hold_force_n``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fp2.control.frames import axis_angle_to_quat, quat_error, quat_mul, quat_to_mat
from fp2_plugins.mujoco.regulation import Measurement, Regulation

PHASES: tuple[str, ...] = ("approach", "enter", "push", "hold")
FORCE_AXES = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
"""S of the push and hold phases: forces along Σ x/y/z, torques in position mode."""


@dataclass(frozen=True)
class EVVisibleWorld:
    """What the cameras show: the nominal socket mouth (3,) m and orientation (wxyz, socket → base), the
    nominal detent class (N), the seat depth and latch travel of the socket model (m), the start pose (7,)
    and the control period (s). None of the unobservable deviations."""

    socket_pos_m: tuple[float, float, float]
    socket_quat: tuple[float, float, float, float]
    detent_force_n: float
    seat_depth_m: float
    latch_travel_m: float
    start_pose: tuple[float, ...]
    dt_s: float

    @property
    def socket_rot(self) -> np.ndarray:
        """(3, 3) socket → base rotation (z = insertion axis)."""
        return quat_to_mat(np.asarray(self.socket_quat, dtype=np.float64))


class EVPlan:
    """The camera-only reference: ``pose(t_s)`` (7,) TCP pose at time ``t_s`` (see the module docstring)."""

    def __init__(self, config: Any, world: EVVisibleWorld) -> None:
        c = config
        start = np.asarray(world.start_pose, dtype=np.float64)
        self.socket_pos = np.asarray(world.socket_pos_m, dtype=np.float64)
        self.socket_quat = np.asarray(world.socket_quat, dtype=np.float64)
        self.axis = world.socket_rot[:, 2]
        self.start_pos, self.start_quat = start[:3].copy(), start[3:].copy()
        self._standoff_m = c.expert_standoff_m
        self.standoff = self.socket_pos - self.axis * c.expert_standoff_m
        delta = self.standoff - self.start_pos
        self._dist = float(np.linalg.norm(delta))
        self._dir = delta / max(self._dist, 1e-12)
        self._turn = quat_error(self.socket_quat, self.start_quat)  # rotation vector, base frame
        self._angle = float(np.linalg.norm(self._turn))
        self._speed = c.expert_approach_speed_mps
        self._rate = c.expert_rotation_rate_radps
        arrive_s = max(self._dist / self._speed, self._angle / self._rate)
        self.enter_start_s = arrive_s + c.expert_settle_s
        self._enter_speed = c.expert_enter_speed_mps
        self.deepest_m = world.seat_depth_m + c.expert_enter_beyond_m
        self.enter_end_s = self.enter_start_s + (self.deepest_m + c.expert_standoff_m) / self._enter_speed

    def pose(self, t_s: float) -> np.ndarray:
        if t_s < self.enter_start_s:
            pos = self.start_pos + min(self._speed * t_s, self._dist) * self._dir
            angle = min(self._rate * t_s, self._angle)
            quat = (
                self.start_quat
                if self._angle < 1e-12
                else quat_mul(axis_angle_to_quat(self._turn, angle), self.start_quat)
            )
            return np.concatenate([pos, quat])
        depth = min(self._enter_speed * (t_s - self.enter_start_s) - self._standoff_m, self.deepest_m)
        return np.concatenate([self.socket_pos + depth * self.axis, self.socket_quat])


class EVRegulator:
    """Feedback-only (Σ, S, Ŵ) for Insert EV Charger: ``act(measurement, reference_pose)`` once per step.

    Built from :class:`EVVisibleWorld` alone; it reads the measured pose and wrench, never the true socket
    pose, latch state, detent or friction. Depth is measured along the nominal axis from the nominal mouth."""

    def __init__(self, config: Any, world: EVVisibleWorld) -> None:
        self.config = config
        self.dt_s = float(world.dt_s)
        plan = EVPlan(config, world)
        self._enter_start_s, self._enter_end_s = plan.enter_start_s, plan.enter_end_s
        self._socket_pos = np.asarray(world.socket_pos_m, dtype=np.float64)
        self._socket_rot = world.socket_rot
        self._axis = self._socket_rot[:, 2]
        self._break_min_n = config.expert_seat_break_frac * world.detent_force_n
        self._jump_m = config.expert_seat_jump_frac * world.latch_travel_m
        self.phase = 0
        self._push_time_s = 0.0
        self._wiggle_time_s: float | None = None
        self._jam_depth_m = 0.0
        self._stall_depth_m = 0.0
        self._stall_time_s = 0.0
        self._hard_depth_m: float | None = None  # depth when this ramp's push passed the seat threshold

    @property
    def phase_name(self) -> str:
        return PHASES[self.phase]

    def _update_stall(self, depth_m: float) -> None:
        """How long the plug has not advanced along the axis (force feedback: it feels stuck)."""
        if abs(depth_m - self._stall_depth_m) < self.config.expert_stall_tol_m:
            self._stall_time_s += self.dt_s
        else:
            self._stall_depth_m, self._stall_time_s = depth_m, 0.0

    def _push_force_n(self) -> float:
        c = self.config
        return min(c.expert_push_start_n + c.expert_push_rate_nps * self._push_time_s, c.expert_push_max_n)

    def _seated(self, depth_m: float) -> bool:
        """The latch-click signature (module docstring): deeper by a latch travel since the push got hard,
        then at rest under the full push."""
        push_n = self._push_force_n()
        if self._hard_depth_m is None and push_n >= self._break_min_n:
            self._hard_depth_m = depth_m
        return (
            self._hard_depth_m is not None
            and push_n >= self.config.expert_push_max_n
            and self._stall_time_s >= self.config.expert_seat_still_s
            and self._stall_depth_m - self._hard_depth_m >= self._jump_m
        )

    def act(self, m: Measurement, reference_pose: np.ndarray) -> Regulation:
        c = self.config
        pos = np.asarray(m.tcp_pose[:3], dtype=np.float64)
        if self.phase == 0 and m.time_s >= self._enter_start_s:
            self.phase = 1
        if self.phase == 1:
            axial_force = float(np.asarray(m.wrench_base[:3]) @ self._axis)
            if axial_force > c.expert_contact_force_n or m.time_s >= self._enter_end_s:
                self.phase = 2
        if self.phase < 2:
            return Regulation.position()
        wrench = np.zeros(6)
        if self.phase == 2:
            depth = float((pos - self._socket_pos) @ self._axis)
            self._update_stall(depth)
            if self._wiggle_time_s is None and self._seated(depth):
                self.phase = 3
        if self.phase == 2:
            if self._wiggle_time_s is not None:
                self._wiggle_time_s += self.dt_s
                moved_on = depth > self._jam_depth_m + c.expert_unjam_progress_m
                if moved_on or self._wiggle_time_s > c.expert_wiggle_max_s:
                    self._wiggle_time_s, self._push_time_s = None, 0.0
                    self._hard_depth_m = None  # the ramp starts again
            elif self._push_force_n() >= c.expert_push_max_n and self._stall_time_s >= c.expert_stall_s:
                # Beyond any detent and nothing moves: wedged (on the chamfer). Ease off and circle the plug
                # with a small lateral force until it moves on, then ramp up again.
                self._wiggle_time_s, self._jam_depth_m = 0.0, depth
            if self._wiggle_time_s is None:
                self._push_time_s += self.dt_s
                wrench[2] = self._push_force_n()
            else:
                angle = 2 * math.pi * self._wiggle_time_s / c.expert_wiggle_period_s
                wrench[:3] = (
                    c.expert_wiggle_force_n * math.cos(angle),
                    c.expert_wiggle_force_n * math.sin(angle),
                    c.expert_push_start_n,
                )
        else:
            wrench[2] = c.expert_hold_force_n
        # Σ: the nominal socket frame seen from the measured TCP (z = insertion axis).
        return Regulation(m.tcp_rotation.T @ self._socket_rot, FORCE_AXES.copy(), wrench)

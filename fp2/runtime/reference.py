"""``ReferenceGenerator``: RFM chunks → the 50 Hz pose reference, continuous across chunk switches.

Timing: the reference sent at policy step k is the pose due at the *end* of that period, ``t_{k+1}``
(robots interpolate from the previous reference over the period, as :meth:`SimArm.step_control` does).
A chunk adopted at step k is aligned with the poses measured up to its observation and the latency
``t_k − t_obs`` (:func:`~fp2.control.alignment.align_chunk`), then re-timed by the quintic spline from
the *commanded* motion state at ``t_k`` (:func:`~fp2.control.spline.retime_chunk`): position, velocity
and acceleration stay continuous, so the arm does not stall at chunk boundaries. With the runtime's
default spline settings the new chunk is first blended into the committed reference over
``SplineConfig.blend_window_s`` (:mod:`fp2.control.blend`) and the spline is a smoothing fit within
``fit_tolerance_mm`` (:mod:`fp2.control.spline_fit`), so noisy or disagreeing chunks are neither
amplified nor jumped to. A chunk that carries its waypoints' times (``chunk_start_s``) is aligned with
them. Past a trajectory's end the last pose is held.

Force axes: along the axes that are force-controlled (S = 1 in Σ) the law ignores the reference, but the
RFM trajectory keeps going (e.g. into the surface being pressed). :class:`ForceAxisRelease` therefore keeps
the reference on force axes at the measured position, and when an axis returns to position mode (π_F
releases it, the safety layer degrades to S = 0) the reference goes back to the trajectory at most at
``release_speed_mps`` — instead of jumping centimetres into the surface, which a position axis would
turn into a force spike.

The safety layer's :class:`~fp2.control.safety.SafeCommand` acts here, on any robot:

* ``hold_reference``: the trajectory clock pauses and the last reference is repeated (when released,
  the trajectory resumes where it paused, without a jump);
* ``reference_offset_base_m``: added to the reference position (the watchdog's retreat);
* ``stiffness_scale`` s < 1: the reference is moved towards the measured pose, ``p = p_meas + s (p_ref −
  p_meas)`` (slerp for the orientation), which scales the spring term ``Kp e`` of an impedance law by
  exactly s without touching the robot's gains (those are blocking to change on real robots). The
  runtime lets s drop at once but rise back only at ``RuntimeConfig.stiffness_recovery_per_s``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from fp2.control.alignment import align_chunk
from fp2.control.blend import blend_onto_committed
from fp2.control.frames import quat_to_mat
from fp2.control.quat import quat_normalize, quat_slerp
from fp2.control.safety import SafeCommand
from fp2.control.spline import MotionState, QuinticTrajectory, retime_chunk
from fp2.runtime.config import RuntimeConfig


@dataclass(frozen=True)
class ChunkAdoption:
    """How one chunk was merged: kept from ``start_index`` on (DTW matched ``matched_index``)."""

    start_index: int
    matched_index: int
    exhausted: bool
    align_cost: float
    first_waypoint_delay_s: float
    align_ms: float
    spline_ms: float


@dataclass(frozen=True)
class Reference:
    """The pose reference of one step: ``pose`` (7,) base frame, ``gripper`` command or None."""

    pose: np.ndarray
    gripper: float | None


class ReferenceGenerator:
    """Holds the current quintic trajectory and its clock; see the module docstring."""

    def __init__(self, config: RuntimeConfig) -> None:
        self.config = config
        self.dt_s = config.policy_period_s
        self.spline_config = dataclasses.replace(config.spline, rate_hz=config.policy_hz)
        self.traj: QuinticTrajectory | None = None
        self.clock_s = 0.0
        self._last_pose = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
        self._last_gripper: float | None = None
        self._held = True

    def reset(self, pose: np.ndarray, gripper: float | None) -> None:
        """Start an episode holding the measured ``pose`` (7,)."""
        self.traj = None
        self.clock_s = 0.0
        self._last_pose = np.asarray(pose, dtype=np.float64).copy()
        self._last_pose[3:] = quat_normalize(self._last_pose[3:])
        self._last_gripper = gripper
        self._held = True

    @property
    def last_pose(self) -> np.ndarray:
        """(7,) the last trajectory reference (before the safety layer's offset / stiffness blend)."""
        return self._last_pose.copy()

    def motion_state(self) -> MotionState:
        """The commanded motion "now" (the last reference): where a new chunk's spline starts."""
        if self.traj is None or self._held:
            p = self._last_pose
            return MotionState(p[:3], p[3:], gripper=self._last_gripper)
        return self.traj.state(self.clock_s)

    def adopt(
        self,
        chunk: np.ndarray,
        chunk_period_s: float,
        recent_poses: np.ndarray,
        latency_s: float,
        *,
        chunk_start_s: float | None = None,
    ) -> ChunkAdoption:
        """Switch to a new chunk ``(H, 7|8)`` observed ``latency_s`` ago; ``recent_poses (K, 7)`` end at the
        observation; ``chunk_start_s``: time of ``chunk[0]`` after the observation, when the chunk carries
        its waypoints' times (None: unknown)."""
        t0 = time.perf_counter()
        start = self.motion_state()
        if self.config.chunk_alignment == "dtw":
            res = align_chunk(
                chunk,
                chunk_period_s,
                recent_poses,
                self.dt_s,
                latency_s,
                self.config.alignment,
                chunk_start_s=chunk_start_s,
            )
            waypoints, delay = res.aligned_chunk, res.first_waypoint_delay_s
            info = (res.start_index, res.matched_index, res.exhausted, res.cost)
        else:
            ahead = latency_s - (chunk_start_s or 0.0)  # now, on the chunk's clock (chunk[0] at 0)
            drop = max(math.ceil(ahead / chunk_period_s - 1e-9), 0)
            exhausted = drop > len(chunk) - 1
            first = min(drop, len(chunk) - 1)
            waypoints = chunk[first:]
            delay = chunk_period_s if exhausted else max(first * chunk_period_s - ahead, 0.0)
            if first > 0:
                delay = min(delay, chunk_period_s)
            info = (first, 0, exhausted, float("nan"))
        t1 = time.perf_counter()
        window = self.spline_config.blend_window_s
        if window > 0 and self.traj is not None and not self._held:
            times = delay + chunk_period_s * np.arange(len(waypoints))
            waypoints = blend_onto_committed(waypoints, times, self.traj, self.clock_s, window)
        self.traj = retime_chunk(
            waypoints, chunk_period_s, first_waypoint_delay_s=delay, start=start, config=self.spline_config
        )
        self.clock_s = 0.0
        self._held = False
        t2 = time.perf_counter()
        return ChunkAdoption(
            start_index=int(info[0]),
            matched_index=int(info[1]),
            exhausted=bool(info[2]),
            align_cost=float(info[3]),
            first_waypoint_delay_s=float(delay),
            align_ms=(t1 - t0) * 1e3,
            spline_ms=(t2 - t1) * 1e3,
        )

    def next(self, hold: bool) -> Reference:
        """The reference due at the end of this step (the trajectory clock pauses while ``hold``)."""
        if hold or self.traj is None:
            self._held = True
            return Reference(self._last_pose.copy(), self._last_gripper)
        self.clock_s += self.dt_s
        s = self.traj.sample(self.clock_s)
        pose = np.concatenate([s.pos, s.quat])
        self._last_pose = pose
        grip = self.traj.gripper(self.clock_s)
        if grip is not None:
            self._last_gripper = grip
        self._held = False
        return Reference(pose.copy(), self._last_gripper)

    def override(self, pose: np.ndarray) -> None:
        """Record an externally chosen reference (regen mode) as the last one, so a chunk switch starts
        from where the arm was actually sent."""
        self._last_pose = np.asarray(pose, dtype=np.float64).copy()
        self._held = True


class ForceAxisRelease:
    """The translational deviation ``d`` (3,) added to the trajectory reference (see the module docstring).

    Each step: along the force axes ``d`` is what puts the reference at the measured position; along the
    other directions it moves back to 0 by at most ``release_speed_mps · dt``; while the safety layer
    holds the reference, ``d`` is frozen too.
    """

    def __init__(self, dt_s: float, release_speed_mps: float) -> None:
        self.max_step_m = float(release_speed_mps) * float(dt_s)
        self.d = np.zeros(3)

    def reset(self) -> None:
        self.d = np.zeros(3)

    def apply(self, traj_pose: np.ndarray, safe: SafeCommand, measured_pose: np.ndarray) -> np.ndarray:
        """(7,) ``traj_pose`` with ``d`` added to its position, after updating ``d`` for this step."""
        if not safe.hold_reference:
            sel = np.asarray(safe.selection[:3]) > 0.5
            axes = (quat_to_mat(measured_pose[3:]) @ np.asarray(safe.sigma_rel))[:, sel]  # (3, m), base
            proj = axes @ axes.T
            d_force = proj @ (np.asarray(measured_pose[:3]) - np.asarray(traj_pose[:3]))
            d_free = (np.eye(3) - proj) @ self.d
            n = float(np.linalg.norm(d_free))
            if n > self.max_step_m:
                d_free *= 1.0 - self.max_step_m / n
            else:
                d_free[:] = 0.0
            self.d = d_force + d_free
        out = np.asarray(traj_pose, dtype=np.float64).copy()
        out[:3] += self.d
        return out


def apply_safe_command(pose_ref: np.ndarray, safe: SafeCommand, measured_pose: np.ndarray) -> np.ndarray:
    """(7,) the reference after the watchdog offset and the stiffness scale (see the module docstring)."""
    pose = np.asarray(pose_ref, dtype=np.float64).copy()
    pose[:3] += np.asarray(safe.reference_offset_base_m, dtype=np.float64)
    s = float(safe.stiffness_scale)
    if s < 1.0:
        meas = np.asarray(measured_pose, dtype=np.float64)
        pose[:3] = meas[:3] + s * (pose[:3] - meas[:3])
        pose[3:] = quat_slerp(meas[3:], pose[3:], s)
    pose[3:] = quat_normalize(pose[3:])
    return pose


__all__ = ["ChunkAdoption", "ForceAxisRelease", "Reference", "ReferenceGenerator", "apply_safe_command"]

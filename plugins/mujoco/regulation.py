"""FP2's decomposition as a contract every task honours: reference motion from what the cameras see, the rest
through (Σ, S, Ŵ) from wrench and proprio feedback.

A task's expert is two parts:

* a **camera-only plan** — the reference TCP pose (and gripper) over time, computed from the task's
  :class:`VisibleWorld` only (object placement, size class, what a camera shows);
* a **regulator** — a :class:`Regulator` built from the same visible world and from nothing else, which maps
  each 50 Hz :class:`Measurement` (time, measured TCP pose/twist, measured wrench, gripper) and the reference
  pose due now to (Σ, S, Ŵ). It never edits the reference.

The env's ``expert_action()`` packs ``(plan pose, regulator (Σ, S, Ŵ))``. ``fp2 sim-check`` measures the
split with three rollouts per world (:func:`run_regulation_bound` is the third): the full expert; the
camera-only reference recorded in a world of the same visible part and replayed with S = 0 (the task needs
force when this fails); and that recorded reference executed with a *fresh* regulator in the re-drawn world —
the **regulation bound**, what FP2 (an RFM that gets the motion right + π_F) can at best reach.

A task env opts in by implementing :meth:`RegulatedTask.visible_world` and
:meth:`RegulatedTask.make_regulator`; :func:`measure` builds the regulator's input from the env's sensors.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from fp2_plugins.mujoco.command import COMMAND_SLICES, pack_command


class VisibleWorld(Protocol):
    """What the cameras show of one world: a frozen dataclass per task (nominal poses, sizes, ...).

    It must not hold any of the unobservable deviations (mm of offset, friction, detent strength, ...)."""


@dataclass(frozen=True)
class Measurement:
    """One 50 Hz sample of what a force-feedback operator (or π_F) can read.

    Attributes:
        time_s: time since the episode started (s).
        tcp_pose: (7,) measured TCP pose, base frame, m + quaternion wxyz.
        tcp_twist: (6,) measured TCP twist [v, ω], base frame, m/s and rad/s.
        wrench_base: (6,) filtered robot-on-environment wrench about the TCP, base-frame components, N / N m.
        wrench_tcp: (6,) the same wrench, TCP-frame components.
        gripper: measured gripper opening in [0, 1].
    """

    time_s: float
    tcp_pose: np.ndarray
    tcp_twist: np.ndarray
    wrench_base: np.ndarray
    wrench_tcp: np.ndarray
    gripper: float

    @property
    def tcp_rotation(self) -> np.ndarray:
        """(3, 3) TCP → base rotation of the measured pose."""
        from fp2.control.frames import quat_to_mat

        return quat_to_mat(np.asarray(self.tcp_pose[3:], dtype=np.float64))


@dataclass(frozen=True)
class Regulation:
    """A regulator's output for one step: Σ relative to the TCP (3, 3), S (6,) in {0, 1}, Ŵ (6,) in Σ."""

    sigma_rel: np.ndarray
    selection: np.ndarray
    wrench: np.ndarray

    @classmethod
    def position(cls) -> Regulation:
        """Position mode on every axis (S = 0, Ŵ = 0, Σ = TCP)."""
        return cls(np.eye(3), np.zeros(6), np.zeros(6))

    def pack(self, reference_pose: np.ndarray, gripper: float = 1.0) -> np.ndarray:
        """The env's (26,) command: ``reference_pose`` (7,) + this regulation."""
        return pack_command(
            np.asarray(reference_pose, dtype=np.float64),
            gripper=gripper,
            sigma_rel=self.sigma_rel,
            selection=self.selection,
            wrench=self.wrench,
        )


@runtime_checkable
class Regulator(Protocol):
    """Feedback-only (Σ, S, Ŵ): built from a :class:`VisibleWorld`, reads only :class:`Measurement` s."""

    phase: int

    def act(self, m: Measurement, reference_pose: np.ndarray) -> Regulation:
        """(Σ, S, Ŵ) for this step from the measurement and the reference pose (7,) due now."""
        ...


@runtime_checkable
class RegulatedTask(Protocol):
    """What a task env provides for the regulation bound (see the module docstring)."""

    def visible_world(self) -> VisibleWorld:
        """The camera-visible part of the current world (after ``reset``)."""
        ...

    def make_regulator(self) -> Regulator:
        """A fresh regulator built from :meth:`visible_world` alone."""
        ...


def measure(env: Any) -> Measurement:
    """The regulator's input from a task env's sensors (``env.arm``) and clock."""
    arm = env.arm
    return Measurement(
        time_s=float(env.episode_time_s),
        tcp_pose=np.asarray(arm.tcp_pose(), dtype=np.float64),
        tcp_twist=np.asarray(arm.tcp_twist(), dtype=np.float64),
        wrench_base=np.asarray(arm.wrench_base(), dtype=np.float64),
        wrench_tcp=np.asarray(arm.wrench_tcp(), dtype=np.float64),
        gripper=float(arm.gripper_opening()),
    )


def reference_of(command: np.ndarray) -> tuple[np.ndarray, float]:
    """The reference pose (7,) and gripper command of a (26,) command."""
    c = np.asarray(command, dtype=np.float64)
    return c[COMMAND_SLICES["pose"]].copy(), float(c[COMMAND_SLICES["gripper"]][0])


__all__ = [
    "Measurement",
    "RegulatedTask",
    "Regulation",
    "Regulator",
    "VisibleWorld",
    "measure",
    "reference_of",
]

"""The task's feedback-only regulator beside FP2's runtime in sim: the runtime bound, on-policy corrections.

:class:`RegulatedRobot` wraps a :class:`fp2.robots.sim.TaskEnvRobot`. Once per 50 Hz step — when the runtime
reads the state — it asks a fresh-per-episode regulator (``env.make_regulator()``: built from the visible
world, reading only :func:`~fp2_plugins.mujoco.regulation.measure`) what (Σ, S, Ŵ) it would command in the
measured state (the regulators take the reference pose due now; none uses it, and the one handed over is
the last one sent). Two uses:

* :meth:`regulator_command` is what the runtime's ``mode="regulator"`` executes in place of π_F's output,
  through the same safety layer: the RFM's motion through FP2's whole runtime (latency, chunk alignment,
  re-timing, spline, safety) with a perfect force half — **the runtime bound** of that RFM, what a π_F that
  learnt the regulator exactly would reach (``fp2 eval --regulator``).
* ``on_step`` receives each step's observation, the command sent and the regulator's answer for that state:
  a π_F rollout labelled by the regulator on the states π_F itself visits (DAgger's relabelling;
  ``fp2 corrections``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from fp2.control.safety import PolicyCommand
from fp2.robots.interface import RobotCommand, RobotState
from fp2.robots.proxy import RobotProxy
from fp2_plugins.mujoco.regulation import RegulatedTask, Regulation, Regulator, measure


@dataclass(frozen=True)
class RegulatedStep:
    """One 50 Hz step: the env observation before it, the command the runtime sent, the regulator's answer."""

    observation: dict[str, Any]
    tcp_twist_base: np.ndarray  # (6,) measured TCP twist, base frame, m/s and rad/s
    command: RobotCommand
    regulation: Regulation
    phase: int


class RegulatedRobot(RobotProxy):
    """A sim robot whose task regulator answers once per step (see the module docstring)."""

    def __init__(self, robot: Any, *, on_step: Callable[[RegulatedStep], None] | None = None) -> None:
        task = robot._task
        if not isinstance(task, RegulatedTask):
            raise TypeError(
                f"{type(task).__name__}: no visible_world()/make_regulator(); the task has no regulator"
            )
        super().__init__(robot)
        self._task = task
        self._on_step = on_step
        self._regulator: Regulator | None = None
        self._reference: np.ndarray | None = None  # the last reference pose sent (7,)
        self._answer: tuple[Regulation, np.ndarray, int] | None = (
            None  # this step's (regulation, twist, phase)
        )

    def reset(self, seed: int | None = None) -> RobotState:
        state = self._robot.reset(seed)
        self._regulator = self._task.make_regulator()  # after reset: built from this world's visible part
        self._reference, self._answer = None, None
        return state

    def read_state(self) -> RobotState:
        state = self._robot.read_state()
        if self._regulator is None:
            raise RuntimeError("RegulatedRobot.read_state: call reset() first")
        m = measure(self._task)
        reference = self._reference if self._reference is not None else np.asarray(m.tcp_pose)
        self._answer = (self._regulator.act(m, reference), m.tcp_twist, int(self._regulator.phase))
        return state

    def regulator_command(self) -> PolicyCommand:
        """The regulator's (Σ, S, Ŵ) for the state read last, as π_F's output would be."""
        if self._answer is None:
            raise RuntimeError("RegulatedRobot.regulator_command: read_state() first")
        r = self._answer[0]
        return PolicyCommand(r.sigma_rel, r.selection.astype(np.float64), r.wrench)

    def send(self, command: RobotCommand) -> None:
        if self._answer is None:
            raise RuntimeError("RegulatedRobot.send: read_state() first")
        if self._on_step is not None:
            regulation, twist, phase = self._answer
            self._on_step(RegulatedStep(self._robot._obs, twist, command, regulation, phase))
        self._reference = np.asarray(command.pose_ref, dtype=np.float64)
        self._robot.send(command)


__all__ = ["RegulatedRobot", "RegulatedStep"]

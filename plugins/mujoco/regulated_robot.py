"""The task's feedback-only regulator beside FP2's runtime in sim: the runtime bound, on-policy corrections.

:class:`RegulatedRobot` wraps a :class:`fp2.robots.sim.TaskEnvRobot`. On every 50 Hz :meth:`send` it asks a
fresh-per-episode regulator (``env.make_regulator()``: built from the visible world, reading only
:func:`~fp2_plugins.mujoco.regulation.measure`) what (Σ, S, Ŵ) it would command for the measured state and
the reference pose the runtime is sending. Two uses:

* ``execute=True`` sends the regulator's (Σ, S, Ŵ) instead of π_F's: the RFM's motion through FP2's whole
  runtime (latency, chunk alignment, re-timing, spline) with a perfect force half — **the runtime bound** of
  that RFM, what a π_F that learnt the regulator exactly would reach (``fp2 eval --regulator``). The
  runtime's own log then shows S = 0 for the commands it computed; the regulator's go to the robot.
* ``on_step`` receives each step's observation, the command sent and the regulator's answer: a π_F rollout
  labelled by the regulator on the states π_F itself visits (DAgger's relabelling; ``fp2 corrections``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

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
    """A sim robot whose task regulator is queried on every step (see the module docstring)."""

    def __init__(
        self,
        robot: Any,
        *,
        execute: bool,
        on_step: Callable[[RegulatedStep], None] | None = None,
    ) -> None:
        task = robot._task
        if not isinstance(task, RegulatedTask):
            raise TypeError(
                f"{type(task).__name__}: no visible_world()/make_regulator(); the task has no regulator"
            )
        super().__init__(robot)
        self._task = task
        self._execute = execute
        self._on_step = on_step
        self._regulator: Regulator | None = None

    def reset(self, seed: int | None = None) -> RobotState:
        state = self._robot.reset(seed)
        self._regulator = self._task.make_regulator()  # after reset: built from this world's visible part
        return state

    def send(self, command: RobotCommand) -> None:
        if self._regulator is None:
            raise RuntimeError("RegulatedRobot.send: call reset() first")
        m = measure(self._task)
        regulation = self._regulator.act(m, np.asarray(command.pose_ref, dtype=np.float64))
        if self._on_step is not None:
            obs = self._robot._obs
            self._on_step(RegulatedStep(obs, m.tcp_twist, command, regulation, int(self._regulator.phase)))
        if self._execute:
            command = RobotCommand(
                pose_ref=command.pose_ref,
                gripper=command.gripper,
                sigma_rel=regulation.sigma_rel,
                selection=regulation.selection,
                wrench_des=regulation.wrench,
            )
        self._robot.send(command)


__all__ = ["RegulatedRobot", "RegulatedStep"]

"""``RobotProxy``: a robot passed through unchanged, for wrappers that watch or alter one call of it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from fp2.robots.interface import Robot, RobotCommand, RobotState


class RobotProxy:
    """Forwards every :class:`~fp2.robots.Robot` call (and any optional extra, e.g. ``close``) to ``robot``;
    a subclass overrides the calls it watches."""

    def __init__(self, robot: Robot) -> None:
        self._robot = robot
        self.period_s = robot.period_s
        self.law_ticks_per_period = robot.law_ticks_per_period

    def __getattr__(self, name: str) -> Any:  # optional extras (privileged_observation, close, …)
        return getattr(self._robot, name)

    def reset(self, seed: int | None = None) -> RobotState:
        return self._robot.reset(seed)

    def read_state(self) -> RobotState:
        return self._robot.read_state()

    def read_images(self, cameras: Sequence[str]) -> dict[str, np.ndarray]:
        return self._robot.read_images(cameras)

    def send(self, command: RobotCommand) -> None:
        self._robot.send(command)

    @property
    def done(self) -> bool:
        return self._robot.done

    def summary(self) -> dict[str, Any]:
        return self._robot.summary()

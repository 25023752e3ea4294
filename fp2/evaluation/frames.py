"""``FrameRecorder``: keeps a rollout's camera images at a low fixed rate, for viewing it afterwards.

The runtime reads cameras only when the RFM asks (2 Hz), so a viewer cannot take its images from the
episode log. :meth:`FrameRecorder.wrap` puts a thin proxy around the robot that, every ``every_steps``-th
50 Hz sample, also reads ``cameras`` and keeps them with the step index — the episode itself is
unchanged (the proxy only reads).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fp2.robots.interface import Robot, RobotState
from fp2.robots.proxy import RobotProxy

VIEW_EVERY_STEPS = 5  # at 50 Hz: 10 frames per second — enough to follow a contact, small on disk


class FrameRecorder:
    """Collects ``{camera: (H, W, 3) uint8}`` every ``every_steps`` policy steps (step 0 included)."""

    def __init__(self, cameras: Sequence[str] = ("global", "wrist"), every_steps: int = 5) -> None:
        if every_steps < 1:
            raise ValueError(f"FrameRecorder: every_steps must be >= 1, got {every_steps}")
        self.cameras = tuple(cameras)
        self.every_steps = int(every_steps)
        self.steps: list[int] = []  # 50 Hz step index of each kept frame
        self.images: dict[str, list[np.ndarray]] = {cam: [] for cam in self.cameras}

    def wrap(self, robot: Robot) -> Robot:
        """``robot`` behind a proxy that records into this recorder."""
        return _RecordingRobot(robot, self)

    def arrays(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """``(steps (N,) int64, {camera: (N, H, W, 3) uint8})``."""
        frames = {
            cam: np.stack(v) if v else np.zeros((0, 0, 0, 3), np.uint8) for cam, v in self.images.items()
        }
        return np.asarray(self.steps, dtype=np.int64), frames

    def _sample(self, step: int, robot: Robot) -> None:
        if step % self.every_steps:
            return
        images = robot.read_images(self.cameras)
        self.steps.append(step)
        for cam in self.cameras:
            self.images[cam].append(np.array(images[cam], dtype=np.uint8, copy=True))


class _RecordingRobot(RobotProxy):
    """The wrapped robot, unchanged, except that each :meth:`read_state` (one per 50 Hz step after
    :meth:`reset`) may also read the cameras for the recorder."""

    def __init__(self, robot: Robot, recorder: FrameRecorder) -> None:
        super().__init__(robot)
        self._recorder = recorder
        self._step = 0

    def reset(self, seed: int | None = None) -> RobotState:
        self._step = 0
        return self._robot.reset(seed)

    def read_state(self) -> RobotState:
        state = self._robot.read_state()
        self._recorder._sample(self._step, self._robot)
        self._step += 1
        return state

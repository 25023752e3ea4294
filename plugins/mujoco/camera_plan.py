"""The camera-only reference of a sim world, as the privileged ``oracle`` backend reads it.

:func:`record_camera_plan` runs the task's expert in a *twin* world with the same visible part and the
unobservable part re-drawn (perturb seed ``seed + PLAN_PERTURB_OFFSET``) and keeps its commanded reference
poses. Because every task's reference motion depends only on the visible world
(:mod:`fp2_plugins.mujoco.regulation`), this is the motion a perfect camera-only planner gives — the upper
bound of what an RFM can learn — and it carries nothing of the evaluated world's hidden part.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fp2.control.quat import quat_normalize

PLAN_PERTURB_OFFSET = 7_919
"""The twin world's perturb seed is the trial seed + this (never the evaluated world's own draw)."""


@dataclass(frozen=True)
class CameraPlan:
    """A time-indexed reference: ``poses`` (T, 7) TCP poses (base frame, m, wxyz) and ``gripper`` (T,), the
    pose due at the end of step k at ``(k + 1) * period_s`` s after the episode started."""

    poses: np.ndarray
    gripper: np.ndarray
    period_s: float

    @property
    def duration_s(self) -> float:
        return len(self.poses) * self.period_s

    def sample(self, times_s: np.ndarray) -> np.ndarray:
        """(K, 8) pose + gripper at ``times_s`` (K,): linear in position and gripper, normalised-lerp in the
        quaternion (hemisphere-aligned); held before the first and after the last entry."""
        t = np.asarray(times_s, dtype=np.float64)
        grid = (np.arange(len(self.poses)) + 1.0) * self.period_s
        u = np.clip((t - grid[0]) / self.period_s, 0.0, len(grid) - 1.0)
        i0 = np.floor(u).astype(int)
        i1 = np.minimum(i0 + 1, len(grid) - 1)
        w = (u - i0)[:, None]
        pos = (1 - w) * self.poses[i0, :3] + w * self.poses[i1, :3]
        q0, q1 = self.poses[i0, 3:], self.poses[i1, 3:].copy()
        q1[np.sum(q0 * q1, axis=1) < 0] *= -1.0
        quat = np.stack([quat_normalize(q) for q in (1 - w) * q0 + w * q1])
        grip = (1 - w[:, 0]) * self.gripper[i0] + w[:, 0] * self.gripper[i1]
        return np.concatenate([pos, quat, grip[:, None]], axis=1)


def record_camera_plan(env: Any, seed: int) -> CameraPlan:
    """The camera-only reference of world ``seed`` of ``env``'s task (same config), from its twin env."""
    from fp2_plugins.mujoco.rollouts import run_expert

    base = getattr(env, "unwrapped", env)
    if not callable(getattr(base, "make_twin", None)):
        raise TypeError(f"{type(base).__name__}: built without make_task_env, so it has no make_twin()")
    twin = base.make_twin()
    try:
        episode = run_expert(twin, int(seed), int(seed) + PLAN_PERTURB_OFFSET)
        period = float(twin.period_s)
    finally:
        twin.close()
    return CameraPlan(np.asarray(episode.reference_poses), np.asarray(episode.gripper), period)


__all__ = ["PLAN_PERTURB_OFFSET", "CameraPlan", "record_camera_plan"]

"""The 8-D pose action view of a task env: what a foundation policy (and lerobot) commands.

FP2's envs take the 26-D command (:mod:`fp2_plugins.mujoco.command`): pose, gripper, Σ, S, Ŵ. A policy
trained on FP2 demos with lerobot outputs the dataset's 8-D ``action`` — TCP pose ``x, y, z`` (m, base
frame), ``qw, qx, qy, qz`` and the gripper opening in [0, 1] (:data:`fp2.backend.TCP_POSE_QUAT_GRIPPER`).
:class:`PoseAction` takes that action and sends it as a command with S = 0 on every axis (pure
impedance; Σ = TCP frame, Ŵ = 0): the RFM alone, as FP2's ``rfm_only`` evaluation runs it.

It also carries the task's name and language instruction (``task`` / ``task_description``), which
lerobot's eval loop reads from each sub-env to fill the policy's ``task`` input.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from fp2.backend import TCP_POSE_QUAT_GRIPPER
from fp2_plugins.mujoco.command import COMMAND_SLICES, pack_command

POSE_ACTION_DIM = len(TCP_POSE_QUAT_GRIPPER.names)  # 8


class PoseAction(gym.ActionWrapper):
    """``env`` (26-D command) seen through the 8-D pose + gripper action."""

    def __init__(self, env: gym.Env, *, task: str, task_description: str) -> None:
        super().__init__(env)
        low, high = env.action_space.low, env.action_space.high
        keep = np.r_[COMMAND_SLICES["pose"], COMMAND_SLICES["gripper"]]
        self.action_space = gym.spaces.Box(low[keep], high[keep], dtype=np.float32)
        self.task = task
        self.task_description = task_description

    def action(self, action: Any) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (POSE_ACTION_DIM,):
            raise ValueError(
                f"action: expected shape ({POSE_ACTION_DIM},) {TCP_POSE_QUAT_GRIPPER.names}, got {a.shape}"
            )
        return pack_command(a[:7], gripper=float(a[7]))

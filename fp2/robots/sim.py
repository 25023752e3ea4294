"""``TaskEnvRobot``: an FP2 MuJoCo task env (:class:`fp2_plugins.mujoco.task_env.TaskEnv`) as a ``Robot``.

One :meth:`TaskEnvRobot.send` is one ``env.step``: the 26-D command (:mod:`fp2_plugins.mujoco.command`)
executes for one 50 Hz period, i.e. ``env.config.control_substeps`` (20) ticks of the hybrid law at
1 kHz inside :meth:`SimArm.step_control`. Cameras are rendered only when :meth:`read_images` asks (the
RFM's 2 Hz), so build the env with ``render_images=False`` unless something else needs every frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from fp2.control.frames import quat_to_mat
from fp2.robots.interface import RobotCommand, RobotState


class TaskEnvRobot:
    """Wraps a TaskEnv (gymnasium API, FP2's 26-D action) behind the :class:`~fp2.robots.Robot` protocol."""

    def __init__(self, env: Any) -> None:
        from fp2_plugins.mujoco.command import pack_command  # the one packing of the flat command

        self._pack = pack_command
        self.env = env
        base = getattr(env, "unwrapped", env)
        self._task = base
        cfg = getattr(base, "config", None)
        substeps = int(getattr(cfg, "control_substeps", 20))
        dt = float(base.arm.dt_s) if hasattr(base, "arm") else 1e-3
        self.period_s = substeps * dt
        self.law_ticks_per_period = substeps
        self._obs: dict[str, Any] = {}
        self._info: dict[str, Any] = {}
        self._t0 = 0.0
        self._terminated = False
        self._truncated = False
        self.steps = 0
        self._seed: int | None = None
        self._camera_plan: Any = None

    # ------------------------------------------------------------------ protocol
    def reset(self, seed: int | None = None) -> RobotState:
        self._seed, self._camera_plan = seed, None
        self._obs, self._info = self.env.reset(seed=seed)
        self._t0 = float(self._info.get("sim_time_s", 0.0))
        self._terminated = self._truncated = False
        self.steps = 0
        return self.read_state()

    def read_state(self) -> RobotState:
        if not self._info:
            raise RuntimeError("TaskEnvRobot.read_state: call reset() first")
        pose = np.asarray(self._info["tcp_pose"], dtype=np.float64).copy()
        wrench_base = np.asarray(self._info["wrench_base"], dtype=np.float64).copy()
        rot = quat_to_mat(pose[3:7])  # TCP → base
        wrench_tcp = np.concatenate([rot.T @ wrench_base[:3], rot.T @ wrench_base[3:]])
        gripper = float(np.asarray(self._obs["agent_pos"])[7])
        t = float(self._info.get("sim_time_s", self.steps * self.period_s)) - self._t0
        return RobotState(
            time_s=t, tcp_pose=pose, gripper=gripper, wrench_tcp=wrench_tcp, wrench_base=wrench_base
        )

    def read_images(self, cameras: Sequence[str]) -> dict[str, np.ndarray]:
        pixels = self._obs.get("pixels") if self._obs else None
        out: dict[str, np.ndarray] = {}
        for cam in cameras:
            if pixels is not None and cam in pixels:
                out[cam] = np.asarray(pixels[cam])
            else:
                out[cam] = self._task.arm.render(cam)
        return out

    def privileged_observation(self, time_s: float) -> dict[str, Any]:
        """Sim-only, for the privileged ``oracle`` backend: this world's camera-only reference
        (:class:`fp2_plugins.mujoco.camera_plan.CameraPlan`, recorded once per episode in a twin world)
        and the observation time (s since reset)."""
        if self._seed is None:
            raise RuntimeError("TaskEnvRobot.privileged_observation: reset(seed) with a seed first")
        if self._camera_plan is None:
            from fp2_plugins.mujoco.camera_plan import record_camera_plan

            self._camera_plan = record_camera_plan(self._task, self._seed)
        return {"privileged.camera_plan": self._camera_plan, "privileged.time_s": float(time_s)}

    def send(self, command: RobotCommand) -> None:
        action = self._pack(
            command.pose_ref,
            gripper=command.gripper,
            sigma_rel=command.sigma_rel,
            selection=command.selection,
            wrench=command.wrench_des,
        )
        self._obs, _, terminated, truncated, self._info = self.env.step(action)
        self._terminated = self._terminated or bool(terminated)
        self._truncated = self._truncated or bool(truncated)
        self.steps += 1

    @property
    def done(self) -> bool:
        return self._terminated or self._truncated

    def summary(self) -> dict[str, Any]:
        task = self._task
        out: dict[str, Any] = {
            "terminated": self._terminated,
            "truncated": self._truncated,
            "sim_unstable": bool(self._info.get("sim_unstable", False)),
        }
        checks = {"success": ("is_success", bool), "score": ("score", float),
                  "reached_contact_phase": ("reached_contact_phase", bool),
                  "failure_category": ("failure_category", lambda v: v)}  # fmt: skip
        for key, (name, cast) in checks.items():
            fn = getattr(task, name, None)
            if callable(fn):
                out[key] = cast(fn())
        return out

    def close(self) -> None:
        self.env.close()


__all__ = ["TaskEnvRobot"]

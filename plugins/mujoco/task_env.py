"""``TaskEnv``: the gymnasium base of FP2's MuJoCo tasks. One ``step`` = one 50 Hz control period.

A task subclasses it and provides four things::

    class PushTable(TaskEnv):
        def scene(self) -> SceneSpec:                          # tool + MJCF fragments
            return SceneSpec(tool=pad_tool(), worldbody='<geom name="table" .../>')

        def reset_task(self, rng: np.random.Generator) -> np.ndarray | None:
            ...                                                # place objects in self.data, randomised by rng
            return np.array([x, y, z, qw, qx, qy, qz])        # initial TCP pose (None: home pose)

        def is_success(self) -> bool: ...
        def expert_action(self) -> np.ndarray: ...             # (26,) command, see fp2_plugins.mujoco.command

and optionally ``task_state()`` (true object state for experts, goes to ``info["task_state"]``),
``is_failure()`` (terminates the episode), ``compute_reward()`` (default: 1.0 on success), ``score()``
(SR tasks: 1.0 / 0.0; CR tasks: the completion fraction), ``expert_phase()``, ``reached_contact_phase()``
and ``failure_category()`` (for evaluation's failure analysis, one of :data:`FAILURE_CATEGORIES`).

Unobservable randomisation. ``reset_task`` first draws the *nominal* world from ``rng`` (what the
cameras can see: object placement, size class, ...) and then the small deviations the cameras cannot
resolve (1–2 mm of position, a few mm of height, ±30 % friction, compliance) from
``self.unobservable_rng(rng)``. ``reset(seed=s, options={"perturb_seed": p})`` keeps the nominal world of
seed ``s`` and re-draws only those deviations from ``p`` — the world ``fp2 sim-check`` replays into. Helpers:
``set_body_pose(name, pos, quat)`` places a free body in ``reset_task``, ``body_pose(name)`` reads one,
``hold_action()`` is a command that stays put, ``wrench_feature_info()`` describes ``obs["wrench"]`` for
dataset export, and ``self.arm`` is the :class:`SimArm` (IK, poses, F/T, cameras).

Action: the flat (26,) FP2 command (:mod:`fp2_plugins.mujoco.command`). Observation (lerobot conventions):
``"pixels": {"global", "wrist"}`` (H, W, 3) uint8 (absent with ``render_images=False``), ``"agent_pos"`` (8,)
TCP pose (base frame, m, wxyz) + measured gripper opening in [0, 1], ``"wrench"`` (6,) filtered
robot-on-environment wrench about the TCP in the TCP frame (N, N m; see :mod:`fp2_plugins.mujoco.sensors`).
``info``: ``is_success``, ``tcp_pose`` (7,), ``tcp_twist`` (6,) base frame, ``wrench_base`` (6,), ``q`` (7,),
``sim_time_s``, ``task_state`` (dict), ``sim_unstable``.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from fp2.control.frames import quat_normalize
from fp2_plugins.mujoco.arm import SceneConfig, ToolSpec, build_model
from fp2_plugins.mujoco.command import (
    COMMAND_DIM,
    COMMAND_SLICES,
    command_bounds,
    pack_command,
    unpack_command,
)
from fp2_plugins.mujoco.sim_robot import CONTROL_SUBSTEPS_50HZ, SimArm, SimArmConfig

CAMERAS: tuple[str, ...] = ("global", "wrist")

# Why a trial failed (None = success). Position errors are the RFM's; the rest are interaction failures.
FAILURE_CATEGORIES: tuple[str, ...] = (
    "position_error",
    "lost_contact",
    "insufficient_force",
    "excess_force_jam",
    "unstable_contact",
)

__all__ = [
    "CAMERAS",
    "COMMAND_DIM",
    "COMMAND_SLICES",
    "FAILURE_CATEGORIES",
    "SceneSpec",
    "TaskEnv",
    "TaskEnvConfig",
    "pack_command",
    "unpack_command",
]


@dataclass(frozen=True)
class SceneSpec:
    """What a task adds to the arm: its tool and raw MJCF fragments (see :func:`.arm.scene_xml`)."""

    tool: ToolSpec
    worldbody: str = ""
    asset: str = ""
    default: str = ""
    contact: str = ""
    equality: str = ""
    actuator: str = ""
    sensor: str = ""
    tendon: str = ""
    scene: SceneConfig = field(default_factory=SceneConfig)


@dataclass(frozen=True)
class TaskEnvConfig:
    episode_steps: int = 400  # 50 Hz periods (8 s)
    control_substeps: int = CONTROL_SUBSTEPS_50HZ  # law ticks per env step (1 kHz / 50 Hz)
    render_images: bool = True
    image_height: int = 96
    image_width: int = 96
    terminate_on_success: bool = False
    settle_steps: int = 0  # env periods of holding still after reset (objects come to rest)
    arm: SimArmConfig = field(default_factory=SimArmConfig)


class TaskEnv(gym.Env, abc.ABC):
    """Base env: builds the scene, runs :class:`SimArm`, assembles observations and info."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}  # noqa: RUF012 - gymnasium's convention

    def __init__(self, config: TaskEnvConfig | None = None, *, render_mode: str | None = None) -> None:
        self.config = config or TaskEnvConfig()
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}: expected None or 'rgb_array'")
        self.render_mode = render_mode
        spec = self.scene()
        self.model = build_model(
            spec.tool,
            scene=spec.scene,
            worldbody=spec.worldbody,
            asset=spec.asset,
            default=spec.default,
            contact=spec.contact,
            equality=spec.equality,
            actuator=spec.actuator,
            sensor=spec.sensor,
            tendon=spec.tendon,
            model_name=type(self).__name__,
        )
        c = self.config
        arm_cfg = c.arm
        if (arm_cfg.camera_height, arm_cfg.camera_width) != (c.image_height, c.image_width):
            from dataclasses import replace

            arm_cfg = replace(arm_cfg, camera_height=c.image_height, camera_width=c.image_width)
        self.arm = SimArm(self.model, config=arm_cfg)
        self.data = self.arm.data
        low, high = command_bounds(np.asarray(arm_cfg.law.max_wrench))
        self.action_space = gym.spaces.Box(low, high, dtype=np.float32)
        obs: dict[str, gym.Space] = {}
        if c.render_images:
            shape = (c.image_height, c.image_width, 3)
            obs["pixels"] = gym.spaces.Dict(
                {cam: gym.spaces.Box(0, 255, shape, dtype=np.uint8) for cam in CAMERAS}
            )
        pos_low = np.array([-2.0] * 3 + [-1.0] * 4 + [0.0], dtype=np.float32)
        obs["agent_pos"] = gym.spaces.Box(
            pos_low, -pos_low + np.eye(8, dtype=np.float32)[7], dtype=np.float32
        )
        obs["wrench"] = gym.spaces.Box(-np.inf, np.inf, (6,), dtype=np.float32)
        self.observation_space = gym.spaces.Dict(obs)
        self._steps = 0
        self._unstable = False
        self._perturb_rng: np.random.Generator | None = None
        self._expert_cache: tuple[int, np.ndarray] | None = None  # (env step, command) of the expert

    # ------------------------------------------------------------------ what a task provides
    @abc.abstractmethod
    def scene(self) -> SceneSpec:
        """The tool and the MJCF fragments of the task's objects (called once, in ``__init__``)."""

    @abc.abstractmethod
    def reset_task(self, rng: np.random.Generator) -> np.ndarray | None:
        """Randomise the task's objects in ``self.data`` (qpos etc.) with ``rng``; return the initial TCP
        pose (7,) for the arm (reached by IK), or None for the home pose. Runs after ``mj_resetData``."""

    @abc.abstractmethod
    def is_success(self) -> bool:
        """Whether the task is accomplished in the current state."""

    @abc.abstractmethod
    def expert_action(self) -> np.ndarray:
        """The scripted expert's (26,) command for the current state (it may read privileged state)."""

    def task_state(self) -> dict[str, Any]:
        """True task state for experts and evaluation (object poses, contact flags, progress, ...)."""
        return {}

    def is_failure(self) -> bool:
        """Unrecoverable states (object dropped, ...): terminate the episode."""
        return False

    def compute_reward(self) -> float:
        return 1.0 if self.is_success() else 0.0

    def score(self) -> float:
        """The task metric of the current state: 1.0 / 0.0 for SR tasks, completion in [0, 1] for CR tasks."""
        return 1.0 if self.is_success() else 0.0

    def expert_phase(self) -> int:
        """The scripted expert's current phase index (recorded as ground truth in demos)."""
        return 0

    def reached_contact_phase(self) -> bool:
        """Whether the task-level motion got the tool to where interaction starts (peg above hole, ...)."""
        return False

    def failure_category(self) -> str | None:
        """Why the episode failed so far (one of FAILURE_CATEGORIES), or None when it succeeded."""
        return None if self.is_success() else "position_error"

    def unobservable_rng(self, rng: np.random.Generator) -> np.random.Generator:
        """The generator for deviations the cameras cannot resolve (see the module docstring)."""
        return rng if self._perturb_rng is None else self._perturb_rng

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        perturb = (options or {}).get("perturb_seed")
        self._perturb_rng = None if perturb is None else np.random.default_rng([int(perturb), 0x5EED])
        mujoco.mj_resetData(self.model, self.data)
        self._expert_cache = None
        tcp_pose = self.reset_task(self.np_random)
        if tcp_pose is None:
            self.arm.reset()
        else:
            pose = np.asarray(tcp_pose, dtype=np.float64)
            if pose.shape != (7,):
                raise ValueError(
                    f"{type(self).__name__}.reset_task returned shape {pose.shape}; expected (7,)"
                )
            self.arm.reset_to_tcp_pose(pose[:3], pose[3:])
        for _ in range(self.config.settle_steps):
            self.arm.step_control(self.arm.command, self.config.control_substeps, interpolate=False)
        self._steps = 0
        self._unstable = False
        return self._observation(), self._info()

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        command, gripper = unpack_command(np.asarray(action, dtype=np.float64))
        self.arm.set_gripper(gripper)
        self.arm.step_control(command, self.config.control_substeps)
        self._steps += 1
        self._unstable = bool(self.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0)
        success = self.is_success()
        terminated = self._unstable or self.is_failure() or (success and self.config.terminate_on_success)
        truncated = self._steps >= self.config.episode_steps
        return (
            self._observation(),
            float(self.compute_reward()),
            bool(terminated),
            bool(truncated),
            self._info(),
        )

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.arm.render("global")

    def close(self) -> None:
        self.arm.close()
        super().close()

    # ------------------------------------------------------------------ helpers for tasks
    def hold_action(self) -> np.ndarray:
        """(26,) command that holds the current reference (position mode everywhere)."""
        cmd = self.arm.command
        return pack_command(np.concatenate([cmd.pos_ref, cmd.quat_ref]), gripper=self._gripper_command())

    def planned_expert_command(self, plan: Any, regulator: Any) -> np.ndarray:
        """(26,) the camera-only ``plan``'s pose at this step's time + ``regulator``'s (Σ, S, Ŵ) for it,
        computed once per env step: calling ``expert_action()`` twice in one step must not advance the
        regulator. The tasks' ``expert_action()`` is this call."""
        from fp2_plugins.mujoco.regulation import measure

        if self._expert_cache is None or self._expert_cache[0] != self._steps:
            ref = plan.pose(self.episode_time_s)
            self._expert_cache = (self._steps, regulator.act(measure(self), ref).pack(ref))
        return self._expert_cache[1].copy()

    def _gripper_command(self) -> float:
        fingers = self.arm.idx.finger_ctrl
        if not fingers:
            return 1.0
        return float(self.data.ctrl[fingers[0]] / self.model.actuator_ctrlrange[fingers[0], 1])

    def wrench_feature_info(self) -> dict[str, Any]:
        """Metadata of ``obs["wrench"]`` for dataset export (frame, units, sign, filtering, rate)."""
        rate = 1.0 / (self.config.control_substeps * self.arm.dt_s)
        return self.arm.ft.feature_info(frame="tcp", rate_hz=rate)

    def set_body_pose(self, body: str, pos: np.ndarray, quat: np.ndarray | None = None) -> None:
        """Place a body with a free joint (in ``reset_task``): position (3,) m, quat (4,) wxyz; at rest."""
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid < 0:
            raise ValueError(f"{type(self).__name__}: no body named {body!r} in the scene")
        jnt = int(self.model.body_jntadr[bid])
        if jnt < 0 or self.model.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"body {body!r} has no free joint (add <freejoint/> to move it at reset)")
        adr, dof = int(self.model.jnt_qposadr[jnt]), int(self.model.jnt_dofadr[jnt])
        self.data.qpos[adr : adr + 3] = pos
        self.data.qpos[adr + 3 : adr + 7] = (1.0, 0.0, 0.0, 0.0) if quat is None else quat_normalize(quat)
        self.data.qvel[dof : dof + 6] = 0.0

    def body_pose(self, body: str) -> np.ndarray:
        """(7,) world pose of a body (position m, quat wxyz) at the last computed state."""
        b = self.data.body(body)
        return np.concatenate([b.xpos, b.xquat])

    @property
    def sim_time_s(self) -> float:
        return float(self.data.time)

    @property
    def period_s(self) -> float:
        """One env step (the 50 Hz control period), s."""
        return self.config.control_substeps * float(self.model.opt.timestep)

    @property
    def episode_time_s(self) -> float:
        """Time since ``reset`` (s): env steps × the control period (settling excluded)."""
        return self._steps * self.period_s

    def _observation(self) -> dict[str, Any]:
        agent_pos = np.concatenate([self.arm.tcp_pose(), [self.arm.gripper_opening()]]).astype(np.float32)
        obs: dict[str, Any] = {}
        if self.config.render_images:
            obs["pixels"] = {cam: self.arm.render(cam) for cam in CAMERAS}
        obs["agent_pos"] = agent_pos
        obs["wrench"] = self.arm.wrench_tcp().astype(np.float32)
        return obs

    def _info(self) -> dict[str, Any]:
        return {
            "is_success": bool(self.is_success()),
            "tcp_pose": self.arm.tcp_pose(),
            "tcp_twist": self.arm.tcp_twist(),
            "wrench_base": self.arm.wrench_base(),
            "q": self.arm.joint_positions(),
            "sim_time_s": self.sim_time_s,
            "sim_unstable": self._unstable,
            "task_state": self.task_state(),
        }

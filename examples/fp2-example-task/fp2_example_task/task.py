"""``press_table``: press a table with ``target_force_n`` for ``hold_s`` — a task on FP2's MuJoCo arm.

What the cameras see is the table's nominal height (drawn from the world seed); what they cannot resolve
is a few millimetres of it (drawn from ``unobservable_rng``). So, as in FP2's own tasks, the expert is a
camera-only plan (descend to ``press_depth_m`` below the seen height, over ``approach_s``) plus a
feedback-only regulator: once the measured normal force passes ``contact_force_n`` it switches the TCP's
z axis to force control with Ŵ_z = ``target_force_n`` (robot-on-environment, TCP frame: pressing reads
fz > 0).
Success: the measured fz stayed within ``band_n`` of the target for the last ``hold_s``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fp2_plugins.mujoco.arm import pusher_tool, sliding_contact_xml, table_xml
from fp2_plugins.mujoco.command import pack_command
from fp2_plugins.mujoco.sim_robot import SimArmConfig
from fp2_plugins.mujoco.task_env import SceneSpec, TaskEnv, TaskEnvConfig

DESCRIPTION = "press a table of uncertain height with a set force and hold it"
DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # TCP z pointing down at the table (wxyz)
Z_FORCE = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # S: force control along the TCP's z only


@dataclass(frozen=True)
class PressTableConfig:
    episode_steps: int = 150  # 3 s at 50 Hz
    table_z_range_m: tuple[float, float] = (0.26, 0.30)  # seen by the cameras
    table_z_unseen_m: float = 0.003  # ± deviation the cameras cannot resolve
    start_above_m: float = 0.03
    approach_s: float = 1.0  # plan: reach press_depth_m below the seen height in this time
    press_depth_m: float = 0.025  # with the law's ~1000 N/m, position control alone presses ~25 N
    target_force_n: float = 10.0
    contact_force_n: float = 1.0  # the regulator's contact threshold
    band_n: float = 2.0
    hold_s: float = 1.0
    arm: SimArmConfig = field(default_factory=SimArmConfig)


VARIANTS: dict[str, tuple[str, ...]] = {"soft_press": ("target_force_n=5.0", "band_n=1.5")}


class PressTableEnv(TaskEnv):
    def __init__(
        self,
        config: PressTableConfig | None = None,
        *,
        render_images: bool = True,
        image_size: int = 96,
        render_mode: str | None = None,
    ) -> None:
        self.task_config = c = config or PressTableConfig()
        self._table_z_max = c.table_z_range_m[1] + c.table_z_unseen_m
        env_config = TaskEnvConfig(
            episode_steps=c.episode_steps,
            render_images=render_images,
            image_height=image_size,
            image_width=image_size,
            arm=c.arm,
        )
        super().__init__(env_config, render_mode=render_mode)
        self._table_pos0 = self.model.body("table").pos.copy()  # its top at _table_z_max
        self._in_band_steps = 0
        self._pressing = False

    def scene(self) -> SceneSpec:
        contact = sliding_contact_xml("tool_tip", "table", body1="tool_mount", body2="table")
        # Built with its top at the highest possible height; reset_task moves the static body down.
        return SceneSpec(tool=pusher_tool(), worldbody=table_xml(self._table_z_max), contact=contact)

    def reset_task(self, rng: np.random.Generator) -> np.ndarray:
        c = self.task_config
        self.seen_z = float(rng.uniform(*c.table_z_range_m))
        self.true_z = self.seen_z + float(self.unobservable_rng(rng).uniform(-1, 1) * c.table_z_unseen_m)
        self.model.body("table").pos[2] = self._table_pos0[2] + self.true_z - self._table_z_max
        self.spot = np.array([rng.uniform(0.42, 0.55), rng.uniform(-0.1, 0.1)])
        self._in_band_steps = 0
        self._pressing = False
        return np.array([*self.spot, self.seen_z + c.start_above_m, *DOWN])

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        c = self.task_config
        obs, reward, terminated, truncated, info = super().step(action)
        in_band = abs(float(obs["wrench"][2]) - c.target_force_n) <= c.band_n
        self._in_band_steps = self._in_band_steps + 1 if in_band else 0
        return obs, reward, terminated, truncated, info

    def is_success(self) -> bool:
        return self._in_band_steps * self.period_s >= self.task_config.hold_s

    def task_state(self) -> dict[str, Any]:
        return {"table_z_m": self.true_z, "in_band_s": self._in_band_steps * self.period_s}

    def reached_contact_phase(self) -> bool:
        return bool(self.arm.wrench_tcp()[2] > self.task_config.contact_force_n)

    def failure_category(self) -> str | None:
        if self.is_success():
            return None
        fz = float(self.arm.wrench_tcp()[2])
        if fz <= self.task_config.contact_force_n:
            return "position_error" if not self._pressing else "lost_contact"
        return "excess_force_jam" if fz > self.task_config.target_force_n else "insufficient_force"

    def plan_pose(self, t_s: float) -> np.ndarray:
        """The camera-only reference (7,): straight down from the start to ``press_depth_m`` below the seen
        height."""
        c = self.task_config
        frac = min(t_s / c.approach_s, 1.0)
        z = self.seen_z + c.start_above_m - frac * (c.start_above_m + c.press_depth_m)
        return np.array([*self.spot, z, *DOWN])

    def expert_action(self) -> np.ndarray:
        c = self.task_config
        self._pressing = self._pressing or float(self.arm.wrench_tcp()[2]) > c.contact_force_n
        pose = self.plan_pose(self.episode_time_s)
        if not self._pressing:
            return pack_command(pose)
        return pack_command(pose, selection=Z_FORCE, wrench=c.target_force_n * Z_FORCE)


def make_env(
    config_overrides: Sequence[str] = (),
    variant: str | None = None,
    *,
    render_images: bool = True,
    image_size: int = 96,
    episode_steps: int | None = None,
    render_mode: str | None = None,
) -> PressTableEnv:
    """The task with a held-out ``variant`` (see :data:`VARIANTS`) and then ``k=v`` config overrides."""
    from fp2_plugins.mujoco.tasks import configure_task

    cfg = configure_task(
        PressTableConfig(),
        VARIANTS,
        variant,
        config_overrides,
        episode_steps=episode_steps,
        task="press_table",
    )
    return PressTableEnv(cfg, render_images=render_images, image_size=image_size, render_mode=render_mode)

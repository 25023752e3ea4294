"""Registers FP2's simulated arm ``sim_panda`` and the four MuJoCo tasks (entry point
``mujoco = "fp2_plugins.mujoco.plugin"``).

Reading this module (every ``fp2`` start does) imports neither MuJoCo nor gymnasium: the factories import
them when a robot or task is built.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
from typing import TYPE_CHECKING, Any

from fp2.plugins import RobotSpec, TaskSpec, hookimpl
from fp2_plugins.mujoco.task_catalog import TASKS

if TYPE_CHECKING:
    from fp2_plugins.mujoco.arm import ToolSpec
    from fp2_plugins.mujoco.sim_robot import SimArm


def make_sim_panda(tool: str | ToolSpec = "pad", config_overrides: Sequence[str] = ()) -> SimArm:
    """A :class:`SimArm` with a named tool (``pad``, ``peg``, ``pusher``, ``gripper``) or a :class:`ToolSpec`,
    in an empty scene; ``config_overrides`` are ``k=v`` strings for :class:`SimArmConfig`
    (e.g. ``law.stiffness=[500,500,500,30,30,30]``)."""
    from fp2.config import apply_overrides
    from fp2_plugins.mujoco.arm import gripper_tool, pad_tool, peg_tool, pusher_tool
    from fp2_plugins.mujoco.sim_robot import SimArm, SimArmConfig

    tools = {"pad": pad_tool, "peg": peg_tool, "pusher": pusher_tool, "gripper": gripper_tool}
    if isinstance(tool, str):
        if tool not in tools:
            raise ValueError(f"tool {tool!r}: expected one of {sorted(tools)} or a ToolSpec")
        tool = tools[tool]()
    return SimArm(tool=tool, config=apply_overrides(SimArmConfig(), config_overrides))


def _make_task(name: str, *args: Any, **kwargs: Any) -> Any:
    from fp2_plugins.mujoco.tasks import build_builtin_task

    return build_builtin_task(name, *args, **kwargs)


@hookimpl
def fp2_register_robots(register: Callable[[RobotSpec], None]) -> None:
    register(
        RobotSpec(
            name="sim_panda",
            factory=make_sim_panda,
            description="MuJoCo Panda-like torque-controlled arm with flange F/T and the 1 kHz hybrid law",
        )
    )


@hookimpl
def fp2_register_tasks(register: Callable[[TaskSpec], None]) -> None:
    for entry in TASKS.values():
        register(
            TaskSpec(
                name=entry.name,
                factory=partial(_make_task, entry.name),
                description=entry.description,
                gym_id=entry.gym_id,
                instruction=entry.instruction,
            )
        )

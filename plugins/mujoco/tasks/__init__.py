"""FP2's four MuJoCo contact-rich tasks, modelled on the paper's real-world ones.

Each task module (``flip_box``, ``insert_ev_charger``, ``insert_peg``, ``wipe_curve``) defines
``make_env(config_overrides=(), variant=None, *, render_images=True, image_size=96, episode_steps=None,
render_mode=None) -> TaskEnv``, ``VARIANTS`` (held-out novel-object variants: name → ``k=v`` overrides),
``INSTRUCTION`` (the language instruction) and ``DESCRIPTION``. Modules are imported only when a task is
built. Importing this package registers the four ``fp2/<Task>-v0`` ids with gymnasium (as ``gym_pusht``
does), so ``gym.make("fp2/InsertPeg-v0")`` works after ``import fp2_plugins.mujoco.tasks``. The names,
ids and descriptions live in :mod:`fp2_plugins.mujoco.task_catalog`, which imports nothing heavy, so
listing plugins stays cheap.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from types import ModuleType
from typing import Any

import gymnasium as gym

from fp2_plugins.mujoco.task_catalog import TASKS, TaskEntry

__all__ = [
    "ACTION_VIEWS",
    "TASKS",
    "TaskEntry",
    "build_builtin_task",
    "configure_task",
    "make_gym_env",
    "make_task_env",
    "register_gym_envs",
    "task_module",
    "task_variants",
]


def task_module(name: str) -> ModuleType:
    if name not in TASKS:
        raise KeyError(f"task {name!r}: expected one of {sorted(TASKS)}")
    return importlib.import_module(TASKS[name].module)


def build_builtin_task(
    name: str, config_overrides: Sequence[str] = (), variant: str | None = None, **env_kwargs: Any
) -> Any:
    """One of FP2's four tasks (the factory the ``mujoco`` plugin registers); use :func:`make_task_env`."""
    module = task_module(name)
    if variant is not None and variant not in module.VARIANTS:
        raise ValueError(f"variant {variant!r} of task {name!r}: expected one of {sorted(module.VARIANTS)}")
    return module.make_env(tuple(config_overrides), variant, **env_kwargs)


def make_task_env(
    name: str, config_overrides: Sequence[str] = (), variant: str | None = None, **env_kwargs: Any
) -> Any:
    """Build task ``name`` — any registered task plugin's, FP2's four included — with ``k=v`` overrides of
    its config and an optional held-out variant (an unknown name is the plugin manager's error, listing
    the registered tasks).

    The env's ``make_twin()`` builds another env of the same task and config without cameras (the
    privileged camera plan runs the expert there)."""
    from fp2.plugins import get_plugin_manager

    factory = get_plugin_manager().task(name).factory
    env = factory(tuple(config_overrides), variant, **env_kwargs)
    twin_kwargs = {**env_kwargs, "render_images": False}
    env.make_twin = lambda: make_task_env(name, config_overrides, variant, **twin_kwargs)
    return env


def configure_task[C](
    default: C,
    variants: dict[str, tuple[str, ...]],
    variant: str | None,
    overrides: Sequence[str],
    *,
    episode_steps: int | None = None,
    task: str = "task",
) -> C:
    """A task's config: the held-out ``variant``'s overrides first, then ``k=v`` ``overrides``, then
    ``episode_steps`` — the one way every task module's ``make_env`` applies them."""
    from dataclasses import replace

    from fp2.config import apply_overrides

    cfg = default
    if variant is not None:
        if variant not in variants:
            raise ValueError(f"variant {variant!r} of {task}: expected one of {sorted(variants)}")
        cfg = apply_overrides(cfg, variants[variant])
    cfg = apply_overrides(cfg, overrides)
    if episode_steps is not None:
        cfg = replace(cfg, episode_steps=int(episode_steps))
    return cfg


def task_variants(name: str) -> tuple[str, ...]:
    return tuple(sorted(task_module(name).VARIANTS))


ACTION_VIEWS: tuple[str, ...] = ("command", "pose")


def make_gym_env(name: str, action_view: str = "command", **kwargs: Any) -> Any:
    """What ``gym.make("fp2/<Task>-v0", ...)`` builds: task ``name`` (kwargs as :func:`make_task_env`)
    taking FP2's 26-D command (``action_view="command"``) or the 8-D pose + gripper action of a
    foundation policy (``"pose"``, :class:`fp2_plugins.mujoco.pose_action.PoseAction`)."""
    if action_view not in ACTION_VIEWS:
        raise ValueError(f"action_view={action_view!r}: expected one of {ACTION_VIEWS}")
    env = make_task_env(name, **kwargs)
    if action_view == "command":
        return env
    from fp2_plugins.mujoco.pose_action import PoseAction

    return PoseAction(env, task=name, task_description=task_module(name).INSTRUCTION)


def register_gym_envs() -> None:
    """Register ``fp2/<Task>-v0`` ids with gymnasium (idempotent; runs when this package is imported)."""
    for entry in TASKS.values():
        if entry.gym_id not in gym.registry:
            gym.register(id=entry.gym_id, entry_point=f"{__name__}:make_gym_env", kwargs={"name": entry.name})


register_gym_envs()

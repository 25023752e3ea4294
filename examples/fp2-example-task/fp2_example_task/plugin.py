"""Registers the ``press_table`` task (entry point ``example_task = "fp2_example_task.plugin"``).

``fp2 plugins`` reads this module at every start, so it imports neither MuJoCo nor gymnasium: the factory
imports the task module when the task is built.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from fp2.plugins import TaskSpec, hookimpl


def make_press_table(config_overrides: Sequence[str] = (), variant: str | None = None, **kwargs: Any) -> Any:
    """The ``press_table`` env: ``k=v`` overrides of :class:`~fp2_example_task.task.PressTableConfig`,
    ``variant`` one of its ``VARIANTS``, ``kwargs`` as the builtin tasks (``render_images``, ``image_size``,
    ``episode_steps``)."""
    from fp2_example_task.task import make_env

    return make_env(config_overrides, variant, **kwargs)


@hookimpl
def fp2_register_tasks(register: Callable[[TaskSpec], None]) -> None:
    register(
        TaskSpec(
            name="press_table",
            factory=make_press_table,
            description="press a table of uncertain height with 10 N for 1 s (example task plugin)",
        )
    )

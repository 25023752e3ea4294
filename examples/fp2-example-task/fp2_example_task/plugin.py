"""Registers the ``press_table`` task (entry point ``example_task = "fp2_example_task.plugin"``).

``fp2 plugins`` reads this module at every start, so it imports neither MuJoCo nor gymnasium: the factory
imports the task module when the task is built.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from fp2.plugins import TaskSpec, hookimpl

INSTRUCTION = "press the table"  # what demos record and the RFM is told
# Label recovery (`fp2 labels`, stage 3) as `k=v` overrides of fp2.labels.LabelConfig: contact just above
# the expert's own 1 N touch threshold, and a press (little motion: the "anchoring" mode) force-controls
# z only, as the expert commands.
LABEL_CONFIG = ("force_threshold_n=1.5", "anchoring_mask=[0,0,1,0,0,0]")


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
            instruction=INSTRUCTION,
            label_config=LABEL_CONFIG,
        )
    )

"""Typed records that plugins register: a name, a factory and a one-line description."""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


@dataclass(frozen=True)
class _Spec:
    name: str
    factory: Callable[..., Any]
    description: str

    def __post_init__(self) -> None:
        if not _NAME.match(self.name):
            raise ValueError(
                f"{type(self).__name__} name {self.name!r}: expected lower_snake_case like 'my_vla'"
            )
        if not callable(self.factory):
            raise TypeError(f"{type(self).__name__} {self.name!r}: factory must be callable")


@dataclass(frozen=True)
class BackendSpec(_Spec):
    """An RFM backend. ``factory(**kwargs)`` returns an :class:`fp2.backend.RFMBackend`.

    The factory must accept ``checkpoint: str | None`` (a local directory) and ``tiny: bool``
    (build a tiny random config offline, for tests).
    """


@dataclass(frozen=True)
class TaskSpec(_Spec):
    """A task. ``factory(config_overrides: Sequence[str] = (), variant: str | None = None, *,
    render_images=True, image_size=96, episode_steps=None)`` returns a gymnasium ``Env`` (for ``fp2 demos``,
    ``sim-check``, ``labels``, ``eval`` and ``pipeline``: a :class:`fp2_plugins.mujoco.task_env.TaskEnv`,
    whose ``expert_action()`` is the task's expert and ``failure_category()`` its failure analysis).

    ``gym_id`` is the id registered with gymnasium (e.g. ``"fp2/InsertPeg-v0"``). ``instruction`` is the
    language instruction demos record and the RFM is told (empty: the description). ``label_config`` is
    the task's label-recovery preset as ``k=v`` overrides of :class:`fp2.labels.LabelConfig` (strings, so
    listing plugins imports nothing; ``None``: no preset, ``fp2 labels`` asks for ``--label-config``).
    """

    gym_id: str | None = None
    instruction: str = ""
    label_config: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.instruction:
            object.__setattr__(self, "instruction", self.description)
        if self.label_config is not None:
            object.__setattr__(self, "label_config", tuple(self.label_config))


@dataclass(frozen=True)
class RobotSpec(_Spec):
    """A robot interface (sim or real) that executes ``(reference pose, Σ, S, Ŵ)`` commands."""


SPEC_KINDS: dict[str, type[_Spec]] = {"backend": BackendSpec, "task": TaskSpec, "robot": RobotSpec}

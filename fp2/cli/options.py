"""Options shared by the writing commands (range-checked by typer before any work).

The training options default to ``None`` ("the stage's own value", so ``--set train.steps=…`` still
works) and show the stage's number in ``--help``."""

from __future__ import annotations

from typing import Any

import typer

from fp2.training.train_config import TrainConfig

OVERWRITE = typer.Option(
    False, "--overwrite", help="Replace this command's own earlier output in --out (nothing else)."
)
DATASETS = typer.Option(..., "--dataset", help="Local LeRobotDataset directory (repeatable).")
JSON = typer.Option(False, "--json", help="Print JSON.")


def _registered_task(name: str | None) -> str | None:
    """``--task`` names a task some plugin registered (FP2's own or a third party's), else a usage error."""
    if name is None:
        return None
    from fp2.plugins import PluginError, UnknownNameError, get_plugin_manager

    try:
        get_plugin_manager().task(name)
    except (UnknownNameError, PluginError) as e:
        raise typer.BadParameter(str(e)) from None
    return name


def task_option(help: str = "Task name (see `fp2 plugins`).", *, required: bool = True) -> Any:
    """``--task``: resolved through the plugin manager, so every registered task works where a builtin
    does and an unknown name exits 2 listing the registered ones."""
    return typer.Option(... if required else None, "--task", help=help, callback=_registered_task)


def out_option(what: str) -> Any:
    """``--out``: a new directory (or this command's own earlier output) for ``what``."""
    return typer.Option(..., "--out", help=f"New directory for {what} (or this command's own, to resume).")


def steps_option(stage: TrainConfig) -> Any:
    return typer.Option(None, "--steps", min=1, help="Optimiser steps.", show_default=str(stage.steps))


def batch_option(stage: TrainConfig) -> Any:
    return typer.Option(
        None,
        "--batch-size",
        min=1,
        help="Examples per optimiser step (global: split over accelerate processes).",
        show_default=str(stage.batch_size),
    )


def lr_option(stage: TrainConfig) -> Any:
    return typer.Option(
        None, "--lr", help="Peak learning rate (> 0), after warm-up.", show_default=f"{stage.lr:g}"
    )


def seed_option(stage: TrainConfig) -> Any:
    return typer.Option(
        None,
        "--seed",
        help="Seed of initialisation, batch order and noise (a run is deterministic per seed on CPU).",
        show_default=str(stage.seed),
    )

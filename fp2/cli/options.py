"""Options shared by the writing commands (range-checked by typer before any work)."""

from __future__ import annotations

import typer

OVERWRITE = typer.Option(
    False, "--overwrite", help="Replace this command's own earlier output in --out (nothing else)."
)
STEPS = typer.Option(None, "--steps", min=1, help="Optimiser steps (default: the stage's).")
BATCH = typer.Option(None, "--batch-size", min=1)
LR = typer.Option(None, "--lr", help="Peak learning rate (> 0).")
SEED = typer.Option(None, "--seed")
DATASETS = typer.Option(..., "--dataset", help="Local LeRobotDataset directory (repeatable).")

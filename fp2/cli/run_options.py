"""The options that name a trained run (``fp2 eval``, ``fp2 corrections``) and how they are read."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import typer

from fp2.output_dir import Input, check_inputs, inputs

RUN = typer.Option(
    None, "--run", help="A run: a directory with run.json (`fp2 pipeline`) or holding the stage outputs."
)
ADAPTED = typer.Option(
    None, "--adapted", help="Stage-1 output (`fp2 adapt`); default: the one --compressor names."
)
COMPRESSOR = typer.Option(
    None,
    "--compressor",
    help="Stage-2 output (`fp2 train compressor`); default: the one --force-policy names.",
)
FORCE_POLICY = typer.Option(None, "--force-policy", help="Stage-3 output (`fp2 train force-policy`).")


def run_inputs(
    run: Path | None,
    adapted: Path | None,
    compressor: Path | None,
    force_policy: Path | None,
    demos: Sequence[Path] = (),
) -> list[Input]:
    """What the command reads, for ``--out`` checks (``--out`` may lie inside ``--run``)."""
    given = inputs("--adapted", [adapted]) + inputs("--compressor", [compressor])
    given += inputs("--force-policy", [force_policy]) + inputs("--demos", demos)
    return inputs("--run", [run], out_may_lie_inside=True) + given


def load_checked_run(
    out: Path,
    run: Path | None,
    adapted: Path | None,
    compressor: Path | None,
    force_policy: Path | None,
    demos: Sequence[Path] = (),
) -> Any:
    """The run's :class:`~fp2.evaluation.run_layout.RunLayout`; ``out`` must not be one of the stage outputs
    found by reading it."""
    from fp2.evaluation.run_layout import load_run

    layout = load_run(run, adapted=adapted, compressor=compressor, force_policy=force_policy, demos=demos)
    check_inputs(out, inputs("an input of the run", layout.paths()))
    return layout

"""``fp2 report``: the paper's Table I / Table II analogues from evaluation directories."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command()
    def report(
        eval_dirs: list[Path] = typer.Argument(
            ..., help="`fp2 eval --out` directories (also `fp2 pipeline`'s eval/<method>)."
        ),
        out: Path = typer.Option(..., "--out", help="Directory for tableN.json and tableN.md."),
        which: list[str] = typer.Option(
            ["1"], "--which", help="Table 1 (methods × tasks) and/or 2 (π_F variants × objects); repeatable."
        ),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing table files in --out."),
    ) -> None:
        """Write table1.json / table2.json (and a markdown rendering of each) from the evals' metrics."""
        from fp2.evaluation.tables import write_tables

        for path in write_tables(out, eval_dirs, which, overwrite=overwrite):
            typer.echo(str(path))

"""``fp2 view``: one rollout record in the rerun viewer (the ``viz`` extra)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from fp2.cli.options import OVERWRITE


def register(app: typer.Typer) -> None:
    @app.command()
    def view(
        record: Path = typer.Argument(
            ...,
            help="An episode record: OUT/view/*.npz of `fp2 eval --view-trials`, or an EpisodeLog file.",
            show_default=False,
        ),
        out: Path | None = typer.Option(
            None, "--out", help="The .rrd file to write.", show_default="RECORD with the suffix .rrd"
        ),
        spawn: bool = typer.Option(
            False, "--spawn", help="Also open the .rrd in the rerun viewer (needs a display)."
        ),
        overwrite: bool = OVERWRITE,
    ) -> None:
        """Log one trial to rerun: cameras, wrench, Σ as axes at the TCP, S, Ŵ, reference vs measured TCP."""
        from fp2.evaluation.rerun_log import log_to_rerun, open_viewer, require_rerun
        from fp2.evaluation.view_record import RecordError, load_view_record
        from fp2.output_dir import check_output_file

        require_rerun()
        try:
            loaded = load_view_record(record)
        except RecordError as e:
            raise typer.BadParameter(str(e), param_hint="RECORD") from None
        path = check_output_file(out or record.with_suffix(".rrd"), suffix=".rrd", overwrite=overwrite)
        log_to_rerun(loaded, path)
        frames = {cam: len(v) for cam, v in loaded.frames.items()}
        if spawn:
            open_viewer(path)
        typer.echo(
            json.dumps({"record": str(record), "steps": len(loaded.log), "frames": frames, "out": str(path)})
        )

"""Sim commands: ``fp2 demos`` (record expert demos) and ``fp2 sim-check`` (expert vs pure pose replay)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from fp2.cli.options import OVERWRITE, task_option

SET_HELP = "Task parameter override key=value (repeatable), e.g. --set clearance_m=0.0002"


def register(app: typer.Typer) -> None:
    @app.command()
    def demos(
        task: str = task_option(),
        episodes: int = typer.Option(..., "--episodes", min=1, help="Successful episodes to record."),
        out: Path = typer.Option(..., "--out", help="New dataset directory (LeRobotDataset v3)."),
        seed: int = typer.Option(0, "--seed", help="First seed (failed attempts are skipped)."),
        variant: str | None = typer.Option(None, "--variant", help="Held-out novel-object variant."),
        image_size: int = typer.Option(64, "--image-size", min=8, help="Camera resolution (square)."),
        overrides: list[str] = typer.Option([], "--set", help=SET_HELP),
        overwrite: bool = OVERWRITE,
    ) -> None:
        """Record scripted-expert demonstrations as a local LeRobotDataset v3 (PNG images, 50 Hz)."""
        from rich.progress import Progress

        from fp2.output_dir import command_output
        from fp2_plugins.mujoco.demos import record_demos

        with command_output(out, "fp2 demos", overwrite=overwrite), Progress() as bar:
            job = bar.add_task(f"demos {task}", total=episodes)
            result = record_demos(
                task,
                episodes,
                out,
                seed=seed,
                variant=variant,
                overrides=overrides,
                image_size=image_size,
                progress=lambda saved, attempts: bar.update(job, completed=saved),
                overwrite=True,  # command_output checked --out; the writer swaps the dataset into it
            )
        typer.echo(json.dumps(result))

    @app.command()
    def video(
        task: str = task_option(),
        out: Path = typer.Option(..., "--out", help="Output .mp4 path."),
        seed: int = typer.Option(0, "--seed", help="World seed of the episode."),
        variant: str | None = typer.Option(None, "--variant", help="Held-out novel-object variant."),
        size: int = typer.Option(256, "--size", min=8, help="Camera resolution (square)."),
        overrides: list[str] = typer.Option([], "--set", help=SET_HELP),
        overwrite: bool = OVERWRITE,
    ) -> None:
        """Render one scripted-expert episode to mp4 (global | wrist camera side by side)."""
        from fp2.output_dir import check_output_file
        from fp2_plugins.mujoco.video import render_expert_video

        check_output_file(out, suffix=".mp4", overwrite=overwrite)
        result = render_expert_video(
            task, out, seed=seed, variant=variant, overrides=overrides, image_size=size
        )
        typer.echo(json.dumps(result))

    @app.command("sim-check")
    def sim_check_cmd(
        task: str = task_option(),
        trials: int = typer.Option(10, "--trials", min=1, help="Worlds to check (three rollouts each)."),
        seed: int = typer.Option(
            777, "--seed", help="First world seed (trials use seed … seed + trials − 1)."
        ),
        variant: str | None = typer.Option(None, "--variant", help="Held-out novel-object variant."),
        overrides: list[str] = typer.Option([], "--set", help=SET_HELP),
        as_json: bool = typer.Option(False, "--json", help="Print JSON."),
    ) -> None:
        """Expert (force feedback) vs its recorded poses replayed with S = 0, in re-drawn worlds."""
        from fp2_plugins.mujoco.rollouts import sim_check

        result = sim_check(task, trials, seed, overrides=overrides, variant=variant)
        if as_json:
            typer.echo(json.dumps(result))
            return
        for key, value in result.items():
            typer.echo(f"{key:28s} {value}")

"""Sim commands: ``fp2 demos`` (record expert demos), ``fp2 video``, ``fp2 sim-check`` (expert vs pure pose
replay vs the regulation bound) and ``fp2 corrections`` (a trained stack's episodes, regulator-labelled)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from fp2.cli.options import OVERWRITE, task_option
from fp2.cli.run_options import ADAPTED, COMPRESSOR, FORCE_POLICY, RUN, load_checked_run, run_inputs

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

    @app.command()
    def corrections(
        task: str = task_option(),
        episodes: int = typer.Option(
            ..., "--episodes", min=1, help="Episodes of the trained stack to record."
        ),
        out: Path = typer.Option(
            ..., "--out", help="New dataset directory (LeRobotDataset v3 + fp2_labels/)."
        ),
        run: Path | None = RUN,
        adapted: Path | None = ADAPTED,
        compressor: Path | None = COMPRESSOR,
        force_policy: Path | None = FORCE_POLICY,
        policy_variant: str | None = typer.Option(
            None,
            "--policy-variant",
            help="Which trained π_F variant of the run.",
            show_default="fp2, else the only one",
        ),
        seed: int = typer.Option(
            50_000, "--seed", help="First world seed (apart from the demos' and the test worlds')."
        ),
        variant: str | None = typer.Option(None, "--variant", help="Held-out novel-object variant."),
        image_size: int = typer.Option(64, "--image-size", min=8, help="Camera resolution (square)."),
        overrides: list[str] = typer.Option([], "--set", help=SET_HELP),
        workers: int = typer.Option(2, "--workers", min=1, help="Parallel episode processes."),
        overwrite: bool = OVERWRITE,
    ) -> None:
        """Sim only (DAgger): record a trained FP2 stack's own episodes, each step labelled with the task's
        feedback-only regulator's (Σ, S, Ŵ); train stages 2–3 on the demos plus this dataset."""
        from rich.progress import Progress

        from fp2.output_dir import command_output
        from fp2_plugins.mujoco.corrections import record_corrections

        reads = run_inputs(run, adapted, compressor, force_policy)
        with command_output(out, "fp2 corrections", reads=reads, overwrite=overwrite), Progress() as bar:
            layout = load_checked_run(out, run, adapted, compressor, force_policy)
            job = bar.add_task(f"corrections {task}", total=episodes)
            result = record_corrections(
                layout,
                task,
                episodes,
                out,
                seed=seed,
                policy_variant=policy_variant,
                image_size=image_size,
                overrides=overrides,
                variant=variant,
                workers=workers,
                progress=lambda i: bar.update(job, completed=i + 1),
                overwrite=True,  # command_output checked --out; the writer swaps the dataset into it
            )
        typer.echo(json.dumps({k: v for k, v in result.items() if k != "episodes_detail"}))

"""``fp2 eval`` and ``fp2 pipeline``."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from fp2.cli.options import OVERWRITE
from fp2.output_dir import command_output, inputs


def register(app: typer.Typer) -> None:
    @app.command("eval")
    def eval_cmd(
        task: str = typer.Option(..., "--task"),
        run: Path = typer.Option(..., "--run", help="A pipeline run directory (holds run.json)."),
        trials: int = typer.Option(25, "--trials", min=1),
        no_fp2: bool = typer.Option(False, "--no-fp2", help="Foundation policy alone (S = 0, impedance)."),
        regen: bool = typer.Option(
            False, "--regen", help="π_F's action re-generation head drives the motion."
        ),
        policy_variant: str = typer.Option("fp2", "--policy-variant", help="Which trained π_F variant."),
        variant: str | None = typer.Option(None, "--variant", help="Held-out task variant (novel objects)."),
        overrides: list[str] = typer.Option([], "--set", help="Task parameter override key=value."),
        seed: int = typer.Option(100_000, "--seed", help="Test worlds use seeds seed … seed + trials − 1."),
        workers: int = typer.Option(2, "--workers", min=1, help="Parallel trial processes."),
        out: Path = typer.Option(..., "--out"),
        as_json: bool = typer.Option(False, "--json"),
        overwrite: bool = OVERWRITE,
    ) -> None:
        """Evaluate on pre-generated test worlds: SR/CR, NFE, failure categories, latency, plots."""
        from fp2.evaluation.run_eval import EvalSpec, evaluate

        method = "foundation" if no_fp2 else ("regen" if regen else "fp2")
        spec = EvalSpec(task, str(run), method, policy_variant=policy_variant, variant=variant,
                        overrides=tuple(overrides))  # fmt: skip
        reads = inputs("--run", [run], out_may_lie_inside=True)
        with command_output(out, "fp2 eval", reads=reads, overwrite=overwrite):
            summary = evaluate(spec, trials, seed, out, workers=workers)
        typer.echo(json.dumps(summary) if as_json else (out / "summary.md").read_text())

    @app.command()
    def pipeline(
        task: str = typer.Option(..., "--task"),
        out: Path = typer.Option(..., "--out"),
        backend: str = typer.Option("toy", "--backend"),
        quick: bool = typer.Option(False, "--quick", help="Small data; finishes in minutes on 2 cores."),
        trials: int | None = typer.Option(None, "--trials", min=1),
        workers: int = typer.Option(2, "--workers", min=1),
        as_json: bool = typer.Option(False, "--json"),
        overwrite: bool = OVERWRITE,
    ) -> None:
        """Demos → pretrain (toy) → adapt → ψ → π_F → eval foundation alone vs FP2 → report."""
        from dataclasses import replace

        with command_output(out, "fp2 pipeline", overwrite=overwrite):
            from fp2.evaluation.pipeline import PipelineConfig, run_pipeline

            kw = {"backend": backend, "workers": workers} | ({"eval_trials": trials} if trials else {})
            cfg = PipelineConfig.quick(task, **kw) if quick else replace(PipelineConfig(task), **kw)
            report = run_pipeline(cfg, out, log=lambda m: typer.echo(m, err=True))
        keys = ("task", "foundation", "fp2", "warnings")
        typer.echo(json.dumps({k: report[k] for k in keys}) if as_json else json.dumps(report, indent=2))

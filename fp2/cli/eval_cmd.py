"""``fp2 eval`` and ``fp2 pipeline``."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from fp2.cli.options import OVERWRITE, task_option
from fp2.cli.run_options import ADAPTED, COMPRESSOR, FORCE_POLICY, RUN, load_checked_run, run_inputs
from fp2.output_dir import command_output


def register(app: typer.Typer) -> None:
    @app.command("eval")
    def eval_cmd(
        task: str = task_option("Sim task to evaluate on (see `fp2 plugins`)."),
        run: Path | None = RUN,
        adapted: Path | None = ADAPTED,
        compressor: Path | None = COMPRESSOR,
        force_policy: Path | None = FORCE_POLICY,
        demos: list[Path] = typer.Option(
            [],
            "--demos",
            help="Demo dataset(s) of the NFE force band (repeatable); default: run.json's, else the "
            "datasets π_F was trained on.",
        ),
        trials: int = typer.Option(25, "--trials", min=1, help="Test worlds (one episode each)."),
        no_fp2: bool = typer.Option(False, "--no-fp2", help="Foundation policy alone (S = 0, impedance)."),
        regen: bool = typer.Option(
            False, "--regen", help="π_F's action re-generation head drives the motion."
        ),
        regulator: bool = typer.Option(
            False,
            "--regulator",
            help="Sim only: the task's feedback-only regulator sets (Σ, S, Ŵ) in place of π_F — the "
            "runtime bound of this RFM (what a perfect π_F would reach with its motion).",
        ),
        policy_variant: str | None = typer.Option(
            None,
            "--policy-variant",
            help="Which trained π_F variant of the run.",
            show_default="fp2, else the run's only one",
        ),
        variant: str | None = typer.Option(None, "--variant", help="Held-out task variant (novel objects)."),
        overrides: list[str] = typer.Option([], "--set", help="Task parameter override key=value."),
        seed: int = typer.Option(100_000, "--seed", help="Test worlds use seeds seed … seed + trials − 1."),
        workers: int = typer.Option(2, "--workers", min=1, help="Parallel trial processes."),
        out: Path = typer.Option(..., "--out", help="New directory for metrics, trials and plots."),
        view_trials: str = typer.Option(
            "",
            "--view-trials",
            help="Trials to keep whole for viewing, e.g. 0,3: OUT/view/<method>_trial<i>.npz (log + camera"
            " frames at 10 fps) and an mp4 (cameras | force vs demo band).",
            show_default="none; 0 with --rerun",
        ),
        rerun: bool = typer.Option(
            False,
            "--rerun",
            help="Also write a rerun .rrd per viewed trial (`pip install 'fp2[viz]'`).",
        ),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON line."),
        overwrite: bool = OVERWRITE,
    ) -> None:
        """Evaluate on pre-generated test worlds: SR/CR, NFE, failure categories, latency, plots.

        Give the run as --run DIR, or its stage outputs (--force-policy alone finds the rest)."""
        viewed = _trial_list(view_trials)
        from fp2.evaluation.run_eval import EvalSpec, evaluate

        if no_fp2 + regen + regulator > 1:
            raise typer.BadParameter("give at most one of --no-fp2, --regen, --regulator")
        method = "foundation" if no_fp2 else ("regen" if regen else ("regulator" if regulator else "fp2"))
        reads = run_inputs(run, adapted, compressor, force_policy, demos)
        with command_output(out, "fp2 eval", reads=reads, overwrite=overwrite):
            layout = load_checked_run(out, run, adapted, compressor, force_policy, demos)
            spec = EvalSpec(task, layout, method, policy_variant=policy_variant, variant=variant,
                            overrides=tuple(overrides))  # fmt: skip
            summary = evaluate(spec, trials, seed, out, workers=workers, view_trials=viewed, rerun=rerun)
        typer.echo(json.dumps(summary) if as_json else (out / "summary.md").read_text())

    @app.command()
    def pipeline(
        task: str = task_option("Sim task (see `fp2 plugins`)."),
        out: Path = typer.Option(
            ..., "--out", help="Run directory: demos, stage outputs, run.json, eval/, report.json."
        ),
        backend: str = typer.Option(
            "toy",
            "--backend",
            help="Backend name; toy is pre-trained (stage 0), others start from a tiny random config.",
        ),
        quick: bool = typer.Option(False, "--quick", help="Small data; finishes in minutes on 2 cores."),
        trials: int | None = typer.Option(
            None, "--trials", min=1, help="Eval trials per method.", show_default="25; 10 with --quick"
        ),
        workers: int = typer.Option(2, "--workers", min=1, help="Parallel eval trial processes."),
        overrides: list[str] = typer.Option(
            [],
            "--set",
            help="PipelineConfig override key=value (repeatable), e.g. --set correction_rounds=0 "
            "(π_F from the demos alone), --set demo_episodes=60.",
        ),
        as_json: bool = typer.Option(
            False,
            "--json",
            help="Print one JSON line {task, trials, foundation, fp2[, fp2_demos_only], regulation_bound,"
            " corrections, contact_phase_rate, force_plot, warnings} (default: the whole report).",
        ),
        overwrite: bool = OVERWRITE,
    ) -> None:
        """Demos → pretrain (toy) → adapt → ψ → π_F → corrections (sim DAgger) → eval → report: the
        foundation policy alone vs FP2, and the regulation bound through the runtime."""
        from dataclasses import replace

        from fp2.config import apply_overrides

        with command_output(out, "fp2 pipeline", overwrite=overwrite):
            from fp2.evaluation.pipeline import PipelineConfig, run_pipeline

            kw = {"backend": backend, "workers": workers} | ({"eval_trials": trials} if trials else {})
            cfg = PipelineConfig.quick(task, **kw) if quick else replace(PipelineConfig(task), **kw)
            cfg = apply_overrides(cfg, overrides)
            report = run_pipeline(cfg, out, log=lambda m: typer.echo(m, err=True))
        keys = ("task", "trials", "foundation", "fp2", "fp2_demos_only", "regulation_bound", "corrections",
                "contact_phase_rate", "force_plot", "warnings")  # fmt: skip
        short = {k: report[k] for k in keys if k in report}
        typer.echo(json.dumps(short) if as_json else json.dumps(report, indent=2))


def _trial_list(text: str) -> tuple[int, ...]:
    """``"0,3"`` → ``(0, 3)``; ``""`` → ``()``."""
    try:
        trials = tuple(int(t) for t in text.replace(" ", "").split(",") if t)
    except ValueError:
        trials = (-1,)
    if any(t < 0 for t in trials):
        raise typer.BadParameter(f"{text!r}: expected trial indices >= 0 separated by commas, e.g. 0,3",
                                 param_hint="--view-trials")  # fmt: skip
    return trials

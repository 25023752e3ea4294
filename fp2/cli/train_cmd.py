"""Training commands: ``fp2 pretrain``, ``fp2 adapt``, ``fp2 train compressor|force-policy``, ``labels``."""

from __future__ import annotations

import enum
import json
from pathlib import Path

import typer

from fp2.cli.options import (
    DATASETS,
    JSON,
    OVERWRITE,
    batch_option,
    lr_option,
    out_option,
    seed_option,
    steps_option,
    task_option,
)
from fp2.config import apply_overrides
from fp2.force_policy.config import FORCE_POLICY_VARIANTS
from fp2.output_dir import command_output, inputs
from fp2.training.train_config import ADAPT_TRAIN, COMPRESSOR_TRAIN, FORCE_POLICY_TRAIN, PRETRAIN_TRAIN

# The π_F variants (Table II ablations; fp2.force_policy.config lists what each one feeds π_F).
Variant = enum.Enum("Variant", {name: name for name in sorted(FORCE_POLICY_VARIANTS)}, type=str)
VARIANT_HELP = (
    "π_F variant: fp2 (z + wrench/proprio), z_only, wp_only, avgpool_wp (mean-pooled tokens), latent_wp "
    "(action latent), fp2_wrist (+ wrist camera); each also with +regen (adds the action head a_F)."
)


def _train_config(base, steps: int | None, batch_size: int | None, lr: float | None, seed: int | None):
    from dataclasses import replace

    changes = {
        k: v
        for k, v in {"steps": steps, "batch_size": batch_size, "lr": lr, "seed": seed}.items()
        if v is not None
    }
    return replace(base, **changes)


def register(app: typer.Typer) -> None:
    train_app = typer.Typer(
        help="Stage 2 (compressor) and stage 3 (force policy) training.", no_args_is_help=True
    )
    app.add_typer(train_app, name="train")

    @app.command()
    def pretrain(
        backend: str = typer.Option("toy", "--backend", help="Only the toy RFM is pre-trained by FP2."),
        dataset: list[Path] = DATASETS,
        out: Path = out_option("the pre-trained toy RFM checkpoint"),
        steps: int | None = steps_option(PRETRAIN_TRAIN),
        batch_size: int | None = batch_option(PRETRAIN_TRAIN),
        lr: float | None = lr_option(PRETRAIN_TRAIN),
        seed: int | None = seed_option(PRETRAIN_TRAIN),
        overrides: list[str] = typer.Option([], "--set", help="Toy RFM config override key=value."),
        overwrite: bool = OVERWRITE,
    ) -> None:
        """Stage 0 (sim only): train the toy RFM from scratch on demos of several tasks."""
        reads = inputs("--dataset", dataset)
        with command_output(out, "fp2 pretrain", reads=reads, overwrite=overwrite):
            from fp2.config import parse_override_value
            from fp2.training.rfm_stages import pretrain_toy

            if backend != "toy":
                raise typer.BadParameter(f"--backend {backend}: stage 0 exists only for the toy RFM (sim)")
            toy = {}
            for item in overrides:
                key, _, value = item.partition("=")
                toy[key] = parse_override_value(value)
            config = _train_config(PRETRAIN_TRAIN, steps, batch_size, lr, seed)
            result = pretrain_toy(dataset, out, config=config, toy_overrides=toy)
        typer.echo(json.dumps({"out": str(out), "final_loss": result.final_loss, "steps": result.steps}))

    @app.command()
    def adapt(
        backend: str = typer.Option(..., "--backend", help="Backend name (see `fp2 plugins`)."),
        base: Path | None = typer.Option(None, "--base", help="Local base checkpoint directory."),
        dataset: list[Path] = DATASETS,
        out: Path = out_option("the adapted backend"),
        lora_rank: int = typer.Option(16, "--lora-rank", min=1, help="LoRA rank r (ignored with --full)."),
        full: bool = typer.Option(False, "--full", help="Full fine-tuning instead of LoRA."),
        tiny: bool = typer.Option(False, "--tiny", help="No --base: start from a tiny random config."),
        steps: int | None = steps_option(ADAPT_TRAIN),
        batch_size: int | None = batch_option(ADAPT_TRAIN),
        lr: float | None = lr_option(ADAPT_TRAIN),
        seed: int | None = seed_option(ADAPT_TRAIN),
        overwrite: bool = OVERWRITE,
    ) -> None:
        """Stage 1: task-adapt a backend on its native inputs (no force) with LoRA or full fine-tuning."""
        reads = inputs("--dataset", dataset) + inputs("--base", [base])
        with command_output(out, "fp2 adapt", reads=reads, overwrite=overwrite):
            from dataclasses import replace

            from fp2.training.rfm_stages import AdaptConfig, adapt_backend

            cfg = AdaptConfig(lora_rank=lora_rank, full=full)
            cfg = replace(cfg, train=_train_config(cfg.train, steps, batch_size, lr, seed))
            result = adapt_backend(backend, base, dataset, out, config=cfg, tiny=tiny)
        typer.echo(
            json.dumps(
                {
                    "out": str(out),
                    "first_loss": result.history[0]["loss"] if result.history else None,
                    "final_loss": result.final_loss,
                    "steps": result.steps,
                    "resumed_from": result.resumed_from,
                }
            )
        )

    @train_app.command("compressor")
    def train_compressor(
        backend: str | None = typer.Option(
            None,
            "--backend",
            help="Backend name; must match the adapted one.",
            show_default="the one --adapted records",
        ),
        adapted: Path = typer.Option(..., "--adapted", help="Stage-1 output directory."),
        dataset: list[Path] = DATASETS,
        out: Path = out_option("ψ, its token cache and report"),
        steps: int | None = steps_option(COMPRESSOR_TRAIN),
        batch_size: int | None = batch_option(COMPRESSOR_TRAIN),
        lr: float | None = lr_option(COMPRESSOR_TRAIN),
        seed: int | None = seed_option(COMPRESSOR_TRAIN),
        save_decoder: bool = typer.Option(
            False, "--save-decoder", help="Also keep the reconstruction decoder."
        ),
        overrides: list[str] = typer.Option([], "--set", help="CompressorStageConfig override key=value."),
        overwrite: bool = OVERWRITE,
    ) -> None:
        """Stage 2: cache the frozen RFM's tokens at 2 Hz and train the context compressor ψ."""
        reads = inputs("--dataset", dataset) + inputs("--adapted", [adapted])
        with command_output(out, "fp2 train compressor", reads=reads, overwrite=overwrite):
            from dataclasses import replace

            from fp2.training.compressor_stage import CompressorStageConfig, train_compressor_stage
            from fp2.training.rfm_stages import adapted_backend_name

            if backend is not None and adapted_backend_name(adapted) != backend:
                raise typer.BadParameter(
                    f"--backend {backend}: {adapted} was adapted from {adapted_backend_name(adapted)!r}"
                )
            cfg = apply_overrides(CompressorStageConfig(), overrides)
            cfg = replace(cfg, train=_train_config(cfg.train, steps, batch_size, lr, seed))
            report = train_compressor_stage(adapted, dataset, out, config=cfg, save_decoder_too=save_decoder)
        typer.echo(json.dumps(report))

    @train_app.command("force-policy")
    def train_force_policy(
        compressor: Path = typer.Option(..., "--compressor", help="Stage-2 output directory."),
        dataset: list[Path] = DATASETS,
        out: Path = out_option("π_F and its report"),
        variant: Variant = typer.Option(Variant("fp2"), "--variant", help=VARIANT_HELP),
        steps: int | None = steps_option(FORCE_POLICY_TRAIN),
        batch_size: int | None = batch_option(FORCE_POLICY_TRAIN),
        lr: float | None = lr_option(FORCE_POLICY_TRAIN),
        seed: int | None = seed_option(FORCE_POLICY_TRAIN),
        overrides: list[str] = typer.Option([], "--set", help="ForcePolicyStageConfig override key=value."),
        overwrite: bool = OVERWRITE,
    ) -> None:
        """Stage 3: train π_F on labels recovered from the demos (RFM and ψ frozen)."""
        reads = inputs("--dataset", dataset) + inputs("--compressor", [compressor])
        with command_output(out, "fp2 train force-policy", reads=reads, overwrite=overwrite):
            from dataclasses import replace

            from fp2.training.force_policy_stage import ForcePolicyStageConfig, train_force_policy_stage

            cfg = apply_overrides(replace(ForcePolicyStageConfig(), variant=variant.value), overrides)
            cfg = replace(cfg, train=_train_config(cfg.train, steps, batch_size, lr, seed))
            report = train_force_policy_stage(compressor, dataset, out, config=cfg)
        typer.echo(json.dumps(report))

    @app.command()
    def labels(
        task: str | None = task_option(
            "Generate expert demos of this task and score labels.", required=False
        ),
        episodes: int = typer.Option(5, "--episodes", min=1, help="Expert episodes to record (with --task)."),
        seed: int = typer.Option(0, "--seed", help="First world seed of the expert episodes (with --task)."),
        dataset: Path | None = typer.Option(
            None, "--dataset", help="Label this dataset and write labels beside it."
        ),
        label_task: str | None = typer.Option(
            None, "--label-config", help="Label preset (default: the task)."
        ),
        as_json: bool = JSON,
        out: Path | None = typer.Option(
            None, "--out", help="With --dataset: write a new dataset, it + the labels as features."
        ),
        overwrite: bool = OVERWRITE,
    ) -> None:
        """Recover (Σ, S, Ŵ) labels: score them against the sim experts, or label an existing dataset
        (beside it in fp2_labels/, or with --out as label.* features of a copy made by lerobot's tools)."""
        if (task is None) == (dataset is None):
            raise typer.BadParameter("give exactly one of --task (evaluate on expert demos) or --dataset")
        if out is not None and dataset is None:
            raise typer.BadParameter("--out: only with --dataset (a new dataset with label features)")
        if dataset is not None:
            from fp2.datasets import dataset_task

            preset = label_task or dataset_task(dataset)
            if out is None:
                from fp2.labels import label_dataset

                result = {"dataset": str(dataset), "labels": str(label_dataset(dataset, preset))}
            else:
                from fp2.labels.features import write_label_features

                reads = inputs("--dataset", [dataset])
                with command_output(out, "fp2 labels", reads=reads, overwrite=overwrite):
                    write_label_features(dataset, out, preset)
                result = {"dataset": str(dataset), "labels": f"{out} (label.* features)"}
        else:
            from fp2.labels_eval import evaluate_labels_on_expert

            result = evaluate_labels_on_expert(task, episodes, seed, label_task=label_task)
        typer.echo(json.dumps(result) if as_json else "\n".join(f"{k:26s} {v}" for k, v in result.items()))

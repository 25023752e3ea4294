"""``fp2 pipeline``: demos → pretrain (toy) → adapt → ψ → π_F → eval foundation alone vs FP2 → report.

Each stage writes into ``<out>/`` and is skipped when its output already exists, so an interrupted
pipeline continues where it stopped (the training stages also resume mid-stage).

The full pipeline pre-trains the toy from scratch (stage 0, multi-task); ``--quick`` starts at stage 1 from
the shipped toy foundation (:mod:`fp2_adapters.toy.foundation`), as a π0.5 user starts from base weights.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from fp2.collected_warnings import collect_warnings, merge
from fp2.evaluation.run_eval import SAFETY_LOGGER, EvalSpec, evaluate
from fp2.evaluation.run_layout import RUN_FILE, load_run
from fp2.training.compressor_stage import CompressorStageConfig, train_compressor_stage
from fp2.training.force_policy_stage import ForcePolicyStageConfig, train_force_policy_stage
from fp2.training.loop import TrainConfig
from fp2.training.rfm_stages import AdaptConfig, adapt_backend, pretrain_toy

# A toy RFM small enough to pre-train on two CPU cores, big enough to learn the motions: the shipped
# foundation's config (scripts/make_toy_foundation.sh); the vision is the default conv-keypoint encoder.
PIPELINE_TOY = {"image_size": 64, "d_model": 64, "num_layers": 2, "num_heads": 4}


@dataclass(frozen=True)
class PipelineConfig:
    task: str
    backend: str = "toy"
    demo_episodes: int = 40
    other_task_episodes: int = 10  # demos of the other tasks for stage 0 (a multi-task "foundation")
    image_size: int = 64
    pretrain_steps: int = 1500
    adapt_steps: int = 600
    compressor_steps: int = 600
    policy_steps: int = 1500
    eval_trials: int = 25
    eval_seed: int = 100_000  # test worlds: seeds eval_seed + i, never used for demos
    workers: int = 2
    policy_variant: str = "fp2"
    base: str | None = None  # a stage-0 checkpoint to adapt; None: the toy is pre-trained here (stage 0)

    @classmethod
    def quick(cls, task: str, **kw: Any) -> PipelineConfig:
        """20 demos, short stages, 20 trials; the toy starts from the shipped foundation."""
        base = cls(task, demo_episodes=20, other_task_episodes=0, pretrain_steps=400, adapt_steps=250,
                   compressor_steps=300, policy_steps=800, eval_trials=20)  # fmt: skip
        if kw.get("backend", "toy") == "toy" and "base" not in kw:
            from fp2_adapters.toy.foundation import foundation_dir

            kw["base"] = str(foundation_dir())
        return replace(base, **kw)


def _done(path: Path, marker: str) -> bool:
    return (path / marker).exists()


def run_pipeline(config: PipelineConfig, out: str | Path, *, log: Any = print) -> dict[str, Any]:
    """Run (or continue) every stage into ``out`` and evaluate; the report (also ``report.json``) lists
    the warnings logged on the way (stages and evals) under ``"warnings"``."""
    with collect_warnings(skip=(SAFETY_LOGGER,)) as warns:
        report = _run_pipeline(config, Path(out), log)
    evals = [json.loads((Path(out) / "eval" / m / "metrics.json").read_text()).get("warnings", []) for m in
             ("foundation", "fp2")]  # fmt: skip
    report["warnings"] = merge(warns, *evals)
    (Path(out) / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def _run_pipeline(config: PipelineConfig, out: Path, log: Any) -> dict[str, Any]:
    from fp2_plugins.mujoco.demos import record_demos
    from fp2_plugins.mujoco.tasks import TASKS

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    # The other tasks' demos feed only stage 0 (the toy pre-trained here); every other run would record
    # them for nothing (30 demos, minutes).
    pretrains = config.backend == "toy" and config.base is None
    others = [t for t in TASKS if t != config.task] if config.other_task_episodes and pretrains else []
    tasks = [config.task, *others]
    demos: dict[str, str] = {}
    for i, task in enumerate(tasks):
        rel = f"demos/{task}"
        n = config.demo_episodes if task == config.task else config.other_task_episodes
        if not _done(out / rel, "meta/info.json"):
            log(f"[pipeline] demos: {task} × {n}")
            record_demos(task, n, out / rel, seed=1000 * i, image_size=config.image_size)
        demos[task] = rel
    policies = {config.policy_variant: f"s3_force_policy/{config.policy_variant}"}
    run = {
        "task": config.task,
        "backend": config.backend,
        "demos": demos,
        "adapted": "s1_adapt",
        "compressor": "s2_compressor",
        "force_policies": policies,
        "config": {k: getattr(config, k) for k in config.__dataclass_fields__},
    }
    (out / RUN_FILE).write_text(json.dumps(run, indent=2) + "\n")
    task_demos = [out / demos[config.task]]
    base = Path(config.base) if config.base is not None else None
    if pretrains:
        if not _done(out / "s0_pretrain", "model.safetensors"):
            log("[pipeline] stage 0: pretrain toy RFM")
            cfg = TrainConfig(steps=config.pretrain_steps, batch_size=32, lr=1e-3, warmup_steps=50)
            pretrain_toy(
                [out / d for d in demos.values()], out / "s0_pretrain", config=cfg, toy_overrides=PIPELINE_TOY
            )
        base = out / "s0_pretrain"
    if not _done(out / "s1_adapt", "fp2_adapted.json"):
        log("[pipeline] stage 1: adapt (LoRA)")
        cfg = AdaptConfig(lora_rank=16, train=TrainConfig(steps=config.adapt_steps, batch_size=32, lr=1e-3))
        # Without a base, lerobot-backed backends build tiny (full size cannot train on 2 CPU cores); the
        # privileged oracle trains nothing and is built at its default size.
        tiny = base is None and config.backend != "oracle"
        adapt_backend(config.backend, base, task_demos, out / "s1_adapt", config=cfg, tiny=tiny)
    if not _done(out / "s2_compressor", "report.json"):
        log("[pipeline] stage 2: compressor")
        cfg = CompressorStageConfig(train=TrainConfig(steps=config.compressor_steps, batch_size=32, lr=1e-3))
        train_compressor_stage(out / "s1_adapt", task_demos, out / "s2_compressor", config=cfg)
    pdir = out / run["force_policies"][config.policy_variant]
    if not _done(pdir, "report.json"):
        log(f"[pipeline] stage 3: force policy ({config.policy_variant})")
        cfg = ForcePolicyStageConfig(
            variant=config.policy_variant,
            train=TrainConfig(steps=config.policy_steps, batch_size=64, lr=1e-3),
        )
        train_force_policy_stage(out / "s2_compressor", task_demos, pdir, config=cfg)
    results: dict[str, Any] = {}
    for method in ("foundation", "fp2"):
        edir = out / "eval" / method
        if not _done(edir, "metrics.json"):
            log(f"[pipeline] eval: {method} × {config.eval_trials}")
            spec = EvalSpec(config.task, load_run(out), method, policy_variant=config.policy_variant,
                            image_size=config.image_size)  # fmt: skip
            evaluate(spec, config.eval_trials, config.eval_seed, edir, workers=config.workers)
        metrics = json.loads((edir / "metrics.json").read_text())["methods"]
        results[method] = next(iter(metrics.values()))
    report = {
        "task": config.task,
        "foundation": {
            "success_rate": results["foundation"]["mean_score"],
            "nfe": results["foundation"]["nfe"],
        },
        "fp2": {"success_rate": results["fp2"]["mean_score"], "nfe": results["fp2"]["nfe"]},
        "trials": config.eval_trials,
        "contact_phase_rate": {m: results[m]["contact_phase_rate"] for m in results},
        # the measured force of FP2's trials against the demos' band (written by the eval)
        "force_plot": next((str(p) for p in sorted((out / "eval" / "fp2").glob("force_*.png"))), None),
        "failures": {m: results[m]["failures"] for m in results},
    }
    return report

"""``fp2 pipeline``: demos → pretrain (toy) → adapt → ψ → π_F → corrections → eval → report.

Each stage writes into ``<out>/`` and is skipped when its output already exists, so an interrupted
pipeline continues where it stopped (the training stages also resume mid-stage).

After stage 3, ``correction_rounds`` DAgger rounds (default 2, none with ``--quick``; sim only,
:mod:`fp2_plugins.mujoco.corrections`): the current stack runs ``correction_episodes`` episodes in training
worlds, the task's feedback-only regulator labels every state it reached, and ψ and π_F are trained again on
the demos plus all corrections so far (``s2_compressor_r<k>``, ``s3_force_policy_r<k>``; ``run.json`` points
at the last round). The evaluation scores, on the same test worlds: the foundation policy alone (S = 0),
FP2, FP2 from the demos alone (the paper's recipe; when there were correction rounds) and the **regulation
bound through the runtime** (``fp2 eval --regulator``: the same RFM with the regulator in place of π_F —
the ceiling FP2 is measured against).

The full pipeline pre-trains the toy from scratch (stage 0, multi-task); ``--quick`` starts at stage 1 from
the shipped toy foundation (:mod:`fp2_adapters.toy.foundation`), as a π0.5 user starts from base weights.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from fp2.collected_warnings import collect_warnings, merge
from fp2.config import require_range
from fp2.datasets import FP2_META_FILE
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
    # DAgger rounds after stage 3 (0: π_F from the demos alone). Two: on the oracle backend flip_box went
    # 0.04 → 0.52 → 0.96 and insert_ev_charger 0.12 → 0.48 → 0.72 (→ 0.84 after a third) over the rounds.
    correction_rounds: int = 2
    correction_episodes: int = 20  # episodes of the current stack per round, labelled by the regulator
    correction_seed: int = 50_000  # round k uses seeds correction_seed + (k − 1) · correction_episodes + i
    evaluate_demos_only: bool = True  # with correction rounds: also score the round-0 π_F
    evaluate_bound: bool = True  # also score the regulator in place of π_F (the runtime bound)
    # task k=v overrides of the evaluation and correction rollouts (not of the demos), e.g. a shorter episode
    rollout_overrides: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        require_range(self, correction_rounds=(0, None), correction_episodes=(1, None))

    @classmethod
    def quick(cls, task: str, **kw: Any) -> PipelineConfig:
        """20 demos, short stages, no correction round, 20 trials; the toy starts from the shipped foundation.

        No corrections: they relabel the states a stack reaches, and the quick toy misses the hole in a
        third of the worlds — one round of 10 episodes left insert_peg at 0.40 vs 0.40 (docs/results.md)
        while adding minutes; ``--set correction_rounds=1`` turns it on."""
        base = cls(task, demo_episodes=20, other_task_episodes=0, pretrain_steps=400, adapt_steps=250,
                   compressor_steps=300, policy_steps=800, eval_trials=20, correction_rounds=0)  # fmt: skip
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
    evals = [
        json.loads(p.read_text()).get("warnings", [])
        for p in sorted((Path(out) / "eval").glob("*/metrics.json"))
    ]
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
    last = f"_r{config.correction_rounds}" if config.correction_rounds else ""  # the final round's ψ and π_F
    policies = {config.policy_variant: f"s3_force_policy{last}/{config.policy_variant}"}
    run = {
        "task": config.task,
        "backend": config.backend,
        "demos": demos,
        "adapted": "s1_adapt",
        "compressor": f"s2_compressor{last}",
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
    variant = config.policy_variant
    pdir = out / f"s3_force_policy/{variant}"
    _train_psi_and_pi(config, out / "s1_adapt", task_demos, out / "s2_compressor", pdir, log)
    rounds = _correction_rounds(config, out, task_demos, log)
    layouts = {"fp2": load_run(out)}
    if config.correction_rounds and config.evaluate_demos_only:
        layouts["fp2_demos_only"] = load_run(
            adapted=out / "s1_adapt", compressor=out / "s2_compressor", force_policy=pdir, demos=task_demos
        )
    methods = {
        "foundation": ("foundation", layouts["fp2"]),
        **{m: ("fp2", lay) for m, lay in layouts.items()},
    }
    if config.evaluate_bound:
        methods["regulator"] = ("regulator", layouts["fp2"])
    results: dict[str, Any] = {}
    for name, (method, layout) in methods.items():
        edir = out / "eval" / name
        if not _done(edir, "metrics.json"):
            log(f"[pipeline] eval: {name} × {config.eval_trials}")
            spec = EvalSpec(config.task, layout, method, policy_variant=variant, image_size=config.image_size,
                            overrides=config.rollout_overrides)  # fmt: skip
            evaluate(spec, config.eval_trials, config.eval_seed, edir, workers=config.workers)
        metrics = json.loads((edir / "metrics.json").read_text())["methods"]
        results[name] = next(iter(metrics.values()))
    report: dict[str, Any] = {"task": config.task}
    for name in results:
        key = "regulation_bound" if name == "regulator" else name
        report[key] = {"success_rate": results[name]["mean_score"], "nfe": results[name]["nfe"]}
    report |= {
        "trials": config.eval_trials,
        "corrections": rounds,
        "contact_phase_rate": {m: results[m]["contact_phase_rate"] for m in results},
        # the measured force of FP2's trials against the demos' band (written by the eval)
        "force_plot": next((str(p) for p in sorted((out / "eval" / "fp2").glob("force_*.png"))), None),
        "failures": {m: results[m]["failures"] for m in results},
    }
    return report


def _train_psi_and_pi(
    config: PipelineConfig, adapted: Path, datasets: list[Path], s2: Path, s3: Path, log: Any, what: str = ""
) -> None:
    """Stage 2 into ``s2`` and stage 3 into ``s3``, both on ``datasets``, each unless already done."""
    if not _done(s2, "report.json"):
        log(f"[pipeline] stage 2: compressor{what}")
        cfg2 = CompressorStageConfig(train=TrainConfig(steps=config.compressor_steps, batch_size=32, lr=1e-3))
        train_compressor_stage(adapted, datasets, s2, config=cfg2)
    if not _done(s3, "report.json"):
        log(f"[pipeline] stage 3: force policy ({config.policy_variant}){what}")
        cfg3 = ForcePolicyStageConfig(
            variant=config.policy_variant,
            train=TrainConfig(steps=config.policy_steps, batch_size=64, lr=1e-3),
        )
        train_force_policy_stage(s2, datasets, s3, config=cfg3)


def _correction_rounds(
    config: PipelineConfig, out: Path, demos: list[Path], log: Any
) -> list[dict[str, Any]]:
    """The DAgger rounds (see the module docstring); per round its corrections' outcome."""
    from fp2_plugins.mujoco.corrections import record_corrections

    variant = config.policy_variant
    datasets = list(demos)
    s2, s3 = out / "s2_compressor", out / f"s3_force_policy/{variant}"
    rounds: list[dict[str, Any]] = []
    for k in range(1, config.correction_rounds + 1):
        cdir = out / "corrections" / f"round{k}"
        if not _done(cdir, f"meta/{FP2_META_FILE}"):
            log(f"[pipeline] corrections: round {k}, {config.correction_episodes} episodes")
            layout = load_run(adapted=out / "s1_adapt", compressor=s2, force_policy=s3, demos=demos)
            seed = config.correction_seed + (k - 1) * config.correction_episodes
            record_corrections(
                layout,
                config.task,
                config.correction_episodes,
                cdir,
                seed=seed,
                image_size=config.image_size,
                overrides=config.rollout_overrides,
                workers=config.workers,
                overwrite=True,  # a round interrupted before its labels: recorded again
            )
        info = json.loads((cdir / "meta" / FP2_META_FILE).read_text())
        rounds.append({"round": k, "episodes": info["episodes"], "success_rate": info["success_rate"],
                       "seeds": [info["seeds"][0], info["seeds"][-1]]})  # fmt: skip
        datasets.append(cdir)
        s2, s3 = out / f"s2_compressor_r{k}", out / f"s3_force_policy_r{k}/{variant}"
        _train_psi_and_pi(
            config, out / "s1_adapt", datasets, s2, s3, log, f" on demos + corrections (round {k})"
        )
    return rounds

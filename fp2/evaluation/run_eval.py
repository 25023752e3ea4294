"""``fp2 eval``: run a trained FP2 stack (or the foundation policy alone) on pre-generated test worlds.

Every method is scored on the same test configurations: trial i resets the task with seed
``seed + i``. Trials run in parallel worker processes (each loads the artefacts once, one torch
thread each) in deterministic sim time, so results do not depend on machine load.
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fp2.collected_warnings import collect_warnings, merge
from fp2.evaluation.records import TrialResult

RUN_FILE = "run.json"
SAFETY_LOGGER = "fp2.control.safety"  # its messages go to the trial records (safety_log)
MAX_SAFETY_RECORDS = 100  # per trial and kind of record: a chattering fault must not bloat the JSON


@dataclass(frozen=True)
class EvalSpec:
    task: str
    run: str  # pipeline run directory (holds run.json)
    method: str  # "foundation" (S = 0, impedance only) | "fp2" | "regen"
    policy_variant: str = "fp2"
    variant: str | None = None  # held-out task variant (novel objects)
    overrides: tuple[str, ...] = ()
    image_size: int = 64
    latency_s: float | None = None


def read_run(run: str | os.PathLike[str]) -> dict[str, Any]:
    from fp2.checkpoint import CheckpointError, read_json_object

    hint = " (train with `fp2 pipeline` first)"
    info = read_json_object(Path(run) / RUN_FILE, where=f"--run {run}", hint=hint)
    missing = [k for k in ("adapted", "compressor", "force_policies", "demos") if k not in info]
    if missing:
        raise CheckpointError(f"--run {run}: {RUN_FILE} lacks {missing}")
    return info


def check_run(spec: EvalSpec) -> None:
    """Before any worker starts: the run's artefacts exist, and each was trained on the one before it
    (fingerprints recorded by stages 2 and 3 match the artefacts the run points at)."""
    from fp2.checkpoint import CheckpointError, read_header
    from fp2.fingerprint import tree_fingerprint
    from fp2.training.rfm_stages import adapted_fingerprint

    run, root = read_run(spec.run), Path(spec.run)
    adapted = root / run["adapted"]
    adapted_fp = adapted_fingerprint(adapted)
    if spec.task not in run["demos"]:
        raise CheckpointError(
            f"--run {spec.run}: has no demos of task {spec.task!r} (has {sorted(run['demos'])})"
        )
    if spec.method == "foundation":
        return
    compressor = root / run["compressor"] / "compressor"
    recorded = read_header(compressor).get("meta", {}).get("adapted_fingerprint")
    if recorded is not None and recorded != adapted_fp:
        raise CheckpointError(
            f"--run {spec.run}: ψ {compressor} was trained on an adapted backend with fingerprint "
            f"{recorded}, but the run's {adapted} has {adapted_fp}; retrain stage 2"
        )
    policies = run["force_policies"]
    if spec.policy_variant not in policies:
        raise CheckpointError(
            f"--policy-variant {spec.policy_variant}: not in {spec.run} (has {sorted(policies)})"
        )
    policy = root / policies[spec.policy_variant]
    meta_path = policy / "fp2_stage3.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    compressor_fp = tree_fingerprint(compressor)
    if meta.get("compressor_fingerprint") not in (None, compressor_fp):
        raise CheckpointError(
            f"--run {spec.run}: π_F {policy} was trained with a ψ of fingerprint "
            f"{meta['compressor_fingerprint']}, but the run's {compressor} has {compressor_fp}; "
            "retrain stage 3"
        )


_WORKER: dict[str, Any] = {}


def _load_stack(spec: EvalSpec) -> Any:
    import torch

    from fp2.compressor import load_compressor
    from fp2.force_policy import load_force_policy
    from fp2.runtime import PolicyStack
    from fp2.training.rfm_stages import load_adapted_backend
    from fp2_plugins.mujoco.tasks import task_module

    torch.set_num_threads(1)
    run = read_run(spec.run)
    root = Path(spec.run)
    backend = load_adapted_backend(root / run["adapted"])
    compressor = policy = None
    if spec.method != "foundation":
        compressor = load_compressor(root / run["compressor"] / "compressor").eval()
        policy = load_force_policy(root / run["force_policies"][spec.policy_variant]).eval()
    return PolicyStack(backend, compressor, policy, instruction=task_module(spec.task).INSTRUCTION)


class _SafetyLogCapture(logging.Handler):
    """Keeps the safety layer's log messages for the trial record instead of loose stderr lines."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


def _init_worker(spec: EvalSpec) -> None:
    # A start-up error is kept and raised by every trial, so it ends the run at once; an initializer
    # that raises would make the pool respawn the worker forever.
    _WORKER.clear()
    _WORKER["spec"] = spec
    capture = _SafetyLogCapture()
    safety_logger = logging.getLogger(SAFETY_LOGGER)
    safety_logger.addHandler(capture)
    safety_logger.propagate = False
    _WORKER["safety_log"] = capture
    with collect_warnings(skip=(SAFETY_LOGGER,)) as startup:
        try:
            _WORKER["stack"] = _load_stack(spec)
        except Exception as e:
            _WORKER["error"] = e
    _WORKER["startup_warnings"] = startup


def _run_trial(args: tuple[int, int]) -> TrialResult:
    from dataclasses import replace

    from fp2.robots.sim import TaskEnvRobot
    from fp2.runtime import RuntimeConfig, run_episode
    from fp2_plugins.mujoco.tasks import make_task_env

    if "error" in _WORKER:
        raise _WORKER["error"]
    trial, seed = args
    spec: EvalSpec = _WORKER["spec"]
    capture: _SafetyLogCapture = _WORKER["safety_log"]
    capture.messages.clear()
    env = make_task_env(
        spec.task, spec.overrides, spec.variant, render_images=True, image_size=spec.image_size
    )
    mode = {"foundation": "foundation_only", "fp2": "fp2", "regen": "regen"}[spec.method]
    stack = _WORKER["stack"]
    policy = getattr(stack, "force_policy", None)
    history = policy.config.history_steps if policy is not None else RuntimeConfig().history_steps
    config = replace(
        RuntimeConfig(), mode=mode, clock="sim", rfm_latency_s=spec.latency_s, history_steps=history
    )
    robot = TaskEnvRobot(env)
    duration = env.config.episode_steps * robot.period_s
    with collect_warnings(skip=(SAFETY_LOGGER,)) as warns:
        try:
            log = run_episode(robot, stack, config, duration_s=duration, seed=seed)
        finally:
            robot.close()
    summary = log.meta.get("robot", {})
    safety_log = [
        {"trial": trial, **{k: e[k] for k in ("step", "time_s", "kind", "detail")}}
        for e in log.events
        if e["source"] == "safety"
    ][:MAX_SAFETY_RECORDS]
    safety_log += [{"trial": trial, "message": m} for m in capture.messages[:MAX_SAFETY_RECORDS]]
    latency = {k: v["median"] for k, v in log.stage_latency_ms().items()}
    return TrialResult(
        task=spec.task,
        method=spec.method if spec.method != "fp2" else f"fp2[{spec.policy_variant}]",
        trial=trial,
        seed=seed,
        success=bool(summary.get("success", False)),
        score=float(summary.get("score", 0.0)),
        failure_category=summary.get("failure_category"),
        reached_contact_phase=bool(summary.get("reached_contact_phase", False)),
        forces_tcp=np.nan_to_num(np.asarray(log.steps["measured_wrench_tcp"])[:, :3]),
        latency_ms=latency,
        safety_events=dict(Counter(str(e["kind"]) for e in log.events)),
        steps=len(log),
        safety_log=safety_log,
        warnings=merge(_WORKER.get("startup_warnings", []), warns),
    )


def run_trials(spec: EvalSpec, trials: int, seed: int, *, workers: int = 2) -> list[TrialResult]:
    """Run ``trials`` episodes (seeds ``seed`` … ``seed + trials − 1``), in ``workers`` processes."""
    from tqdm.auto import tqdm

    if trials < 1:
        from fp2.config import ConfigError

        raise ConfigError(f"--trials: expected >= 1, got {trials}")
    jobs = [(i, seed + i) for i in range(trials)]
    results: list[TrialResult] = []
    with tqdm(total=trials, desc=f"eval {spec.task} {spec.method}", unit="trial", dynamic_ncols=True) as bar:
        if workers <= 1 or trials == 1:
            _init_worker(spec)
            for job in jobs:
                results.append(_run_trial(job))
                bar.update(1)
        else:
            ctx = mp.get_context("spawn")  # fork after torch/MuJoCo init is unsafe
            with ctx.Pool(min(workers, trials), initializer=_init_worker, initargs=(spec,)) as pool:
                for result in pool.imap_unordered(_run_trial, jobs):
                    results.append(result)
                    bar.update(1)
    return sorted(results, key=lambda r: r.trial)


def demo_forces_of(run: str | os.PathLike[str], task: str) -> list[np.ndarray]:
    """The demonstrations' measured 3-D force (TCP frame) of ``task``: the NFE reference band."""
    from fp2.datasets import load_episode_arrays

    info = read_run(run)
    root = Path(run) / info["demos"][task]
    return [ep["observation.wrench"][:, :3] for ep in load_episode_arrays(root, keys=("observation.wrench",))]


def evaluate(
    spec: EvalSpec, trials: int, seed: int, out: str | os.PathLike[str], *, workers: int = 2
) -> dict[str, Any]:
    """Run, summarise and report one method; returns the summary as JSON-able dict."""
    from fp2.evaluation.plots import plot_failure_bars, plot_force_profiles
    from fp2.evaluation.records import save_trials, summarize
    from fp2.evaluation.report import write_metrics, write_summary

    out = Path(out)
    check_run(spec)
    with collect_warnings(skip=(SAFETY_LOGGER,)) as warns:
        results = run_trials(spec, trials, seed, workers=workers)
        out.mkdir(parents=True, exist_ok=True)  # only now: a failed run leaves no empty --out
        demos = demo_forces_of(spec.run, spec.task)
        summary = summarize(results, demos)
    warnings = merge(warns, *(r.warnings for r in results))
    name = results[0].method
    save_trials(out / f"trials_{_safe(name)}", results)
    write_metrics(
        out,
        {name: summary},
        extra={
            "task": spec.task,
            "seed": seed,
            "trials": trials,
            "variant": spec.variant,
            "warnings": warnings,
        },
    )
    write_summary(out, {name: summary}, title=f"{spec.task}: {name}", cr_task=spec.task == "wipe_curve")
    if warnings:
        with (out / "summary.md").open("a") as f:
            f.write("\n## Warnings\n\n" + "".join(f"- {w}\n" for w in warnings))
    plot_force_profiles(
        out / f"force_{_safe(name)}.png", demos, {name: results}, title=f"{spec.task}: {name}"
    )
    plot_failure_bars(out / f"failures_{_safe(name)}.png", {name: summary}, title=f"{spec.task}: outcomes")
    return {**summary.to_json(), "warnings": warnings}


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)

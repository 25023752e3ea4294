"""``fp2 eval``: run a trained FP2 stack (or the foundation policy alone) on pre-generated test worlds.

Every method is scored on the same test configurations: trial i resets the task with seed
``seed + i``. Trials run in parallel worker processes (each loads the artefacts once, one torch
thread each) in deterministic sim time, so results do not depend on machine load.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fp2.evaluation.records import TrialResult

RUN_FILE = "run.json"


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
    path = Path(run) / RUN_FILE
    if not path.is_file():
        from fp2.checkpoint import CheckpointError

        raise CheckpointError(f"--run {run}: no {RUN_FILE} (train with `fp2 pipeline` first)")
    return json.loads(path.read_text())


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


def _init_worker(spec: EvalSpec) -> None:
    _WORKER["spec"] = spec
    _WORKER["stack"] = _load_stack(spec)


def _run_trial(args: tuple[int, int]) -> TrialResult:
    from dataclasses import replace

    from fp2.robots.sim import TaskEnvRobot
    from fp2.runtime import RuntimeConfig, run_episode
    from fp2_plugins.mujoco.tasks import make_task_env

    trial, seed = args
    spec: EvalSpec = _WORKER["spec"]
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
    try:
        log = run_episode(robot, stack, config, duration_s=duration, seed=seed)
    finally:
        robot.close()
    summary = log.meta.get("robot", {})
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
    )


def run_trials(spec: EvalSpec, trials: int, seed: int, *, workers: int = 2) -> list[TrialResult]:
    """Run ``trials`` episodes (seeds ``seed`` … ``seed + trials − 1``), in ``workers`` processes."""
    jobs = [(i, seed + i) for i in range(trials)]
    if workers <= 1 or trials == 1:
        _init_worker(spec)
        return [_run_trial(j) for j in jobs]
    ctx = mp.get_context("spawn")  # fork after torch/MuJoCo init is unsafe
    with ctx.Pool(min(workers, trials), initializer=_init_worker, initargs=(spec,)) as pool:
        return sorted(pool.map(_run_trial, jobs), key=lambda r: r.trial)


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
    out.mkdir(parents=True, exist_ok=True)
    results = run_trials(spec, trials, seed, workers=workers)
    demos = demo_forces_of(spec.run, spec.task)
    summary = summarize(results, demos)
    name = results[0].method
    save_trials(out / f"trials_{_safe(name)}", results)
    write_metrics(
        out,
        {name: summary},
        extra={"task": spec.task, "seed": seed, "trials": trials, "variant": spec.variant},
    )
    write_summary(out, {name: summary}, title=f"{spec.task}: {name}", cr_task=spec.task == "wipe_curve")
    plot_force_profiles(
        out / f"force_{_safe(name)}.png", demos, {name: results}, title=f"{spec.task}: {name}"
    )
    plot_failure_bars(out / f"failures_{_safe(name)}.png", {name: summary}, title=f"{spec.task}: outcomes")
    return summary.to_json()


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)

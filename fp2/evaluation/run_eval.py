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
from collections.abc import Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from fp2.collected_warnings import collect_warnings, merge
from fp2.evaluation.frames import VIEW_EVERY_STEPS, FrameRecorder
from fp2.evaluation.records import TrialResult
from fp2.evaluation.rollout import WITHOUT_FP2, demo_forces, load_policy_stack, roll_out
from fp2.evaluation.run_layout import RUN_FILE, RunLayout, load_run
from fp2.evaluation.view_record import ViewRecord
from fp2.training.force_policy_stage import STAGE3_FILE

__all__ = ["RUN_FILE", "EvalSpec", "check_run", "evaluate", "run_trials"]

SAFETY_LOGGER = "fp2.control.safety"  # its messages go to the trial records (safety_log)
MAX_SAFETY_RECORDS = 100  # per trial and kind of record: a chattering fault must not bloat the JSON


@dataclass(frozen=True)
class EvalSpec:
    task: str
    run: RunLayout  # the run's artefacts (:func:`~fp2.evaluation.run_layout.load_run`; a path is loaded)
    # "foundation" (S = 0, impedance only) | "fp2" | "regen" | "regulator" (sim regulator as π_F: the bound)
    method: str
    policy_variant: str | None = None  # None: "fp2", else the run's only π_F
    variant: str | None = None  # held-out task variant (novel objects)
    overrides: tuple[str, ...] = ()
    image_size: int = 64
    latency_s: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.run, RunLayout):  # a run directory (run.json or stage outputs)
            object.__setattr__(self, "run", load_run(self.run))


def check_run(spec: EvalSpec) -> None:
    """Before any worker starts: the run's artefacts exist, and each was trained on the one before it
    (fingerprints recorded by stages 2 and 3 match the artefacts the run points at)."""
    from fp2.checkpoint import CheckpointError, read_header
    from fp2.fingerprint import tree_fingerprint
    from fp2.training.rfm_stages import adapted_fingerprint

    run = spec.run
    adapted_fp = adapted_fingerprint(run.adapted)
    run.demos_for(spec.task)
    if spec.method in WITHOUT_FP2:
        return
    compressor = Path(run.require_compressor()) / "compressor"
    recorded = read_header(compressor).get("meta", {}).get("adapted_fingerprint")
    if recorded is not None and recorded != adapted_fp:
        raise CheckpointError(
            f"{run.where}: ψ {compressor} was trained on an adapted backend with fingerprint "
            f"{recorded}, but the run's {run.adapted} has {adapted_fp}; retrain stage 2"
        )
    _, policy_dir = run.force_policy(spec.policy_variant)
    policy = Path(policy_dir)
    meta_path = policy / STAGE3_FILE
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    compressor_fp = tree_fingerprint(compressor)
    if meta.get("compressor_fingerprint") not in (None, compressor_fp):
        raise CheckpointError(
            f"{run.where}: π_F {policy} was trained with a ψ of fingerprint "
            f"{meta['compressor_fingerprint']}, but the run's {compressor} has {compressor_fp}; "
            "retrain stage 3"
        )


_WORKER: dict[str, Any] = {}


def _load_stack(spec: EvalSpec) -> Any:
    import torch

    torch.set_num_threads(1)
    return load_policy_stack(
        spec.run,
        task=spec.task,
        with_fp2=spec.method not in WITHOUT_FP2,
        policy_variant=spec.policy_variant,
    )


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


def _run_trial(args: tuple[int, int, bool]) -> tuple[TrialResult, ViewRecord | None]:
    if "error" in _WORKER:
        raise _WORKER["error"]
    trial, seed, keep_view = args
    spec: EvalSpec = _WORKER["spec"]
    capture: _SafetyLogCapture = _WORKER["safety_log"]
    capture.messages.clear()
    if keep_view:
        from fp2_plugins.mujoco.task_env import CAMERAS

        frames: FrameRecorder | None = FrameRecorder(CAMERAS, VIEW_EVERY_STEPS)
    else:
        frames = None
    with collect_warnings(skip=(SAFETY_LOGGER,)) as warns:
        log = roll_out(
            spec.task,
            _WORKER["stack"],
            seed=seed,
            method=spec.method,
            image_size=spec.image_size,
            overrides=spec.overrides,
            variant=spec.variant,
            latency_s=spec.latency_s,
            frames=frames,
        )
    summary = log.meta.get("robot", {})
    safety_log = [
        {"trial": trial, **{k: e[k] for k in ("step", "time_s", "kind", "detail")}}
        for e in log.events
        if e["source"] == "safety"
    ][:MAX_SAFETY_RECORDS]
    safety_log += [{"trial": trial, "message": m} for m in capture.messages[:MAX_SAFETY_RECORDS]]
    latency = {k: v["median"] for k, v in log.stage_latency_ms().items()}
    method = spec.method if spec.method != "fp2" else f"fp2[{spec.policy_variant}]"
    result = TrialResult(
        task=spec.task,
        method=method,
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
    if frames is None:
        return result, None
    frame_steps, images = frames.arrays()
    info = {"task": spec.task, "method": method, "trial": trial, "seed": seed, "success": result.success,
            "score": result.score, "failure_category": result.failure_category,
            "fps": round(float(log.meta["config"]["policy_hz"]) / VIEW_EVERY_STEPS)}  # fmt: skip
    return result, ViewRecord(log, info, frame_steps, images)


def run_trials(
    spec: EvalSpec,
    trials: int,
    seed: int,
    *,
    workers: int = 2,
    view_trials: Sequence[int] = (),
    views: dict[int, ViewRecord] | None = None,
) -> list[TrialResult]:
    """Run ``trials`` episodes (seeds ``seed`` … ``seed + trials − 1``), in ``workers`` processes; the
    trials in ``view_trials`` also keep camera frames, and their :class:`ViewRecord` goes into ``views``."""
    from tqdm.auto import tqdm

    from fp2.config import ConfigError

    if trials < 1:
        raise ConfigError(f"--trials: expected >= 1, got {trials}")
    outside = sorted(set(view_trials) - set(range(trials)))
    if outside:
        raise ConfigError(
            f"--view-trials: {outside} not among the trials 0 … {trials - 1} (--trials {trials})"
        )
    jobs = [(i, seed + i, i in view_trials) for i in range(trials)]
    results: list[TrialResult] = []
    with ExitStack() as stack:
        bar = stack.enter_context(
            tqdm(total=trials, desc=f"eval {spec.task} {spec.method}", unit="trial", dynamic_ncols=True)
        )
        if workers <= 1 or trials == 1:
            _init_worker(spec)
            done: Iterator[tuple[TrialResult, ViewRecord | None]] = map(_run_trial, jobs)
        else:
            ctx = mp.get_context("spawn")  # fork after torch/MuJoCo init is unsafe
            pool = stack.enter_context(
                ctx.Pool(min(workers, trials), initializer=_init_worker, initargs=(spec,))
            )
            done = pool.imap_unordered(_run_trial, jobs)
        for result, view in done:
            results.append(result)
            if view is not None and views is not None:
                views[result.trial] = view
            bar.update(1)
    return sorted(results, key=lambda r: r.trial)


def evaluate(
    spec: EvalSpec,
    trials: int,
    seed: int,
    out: str | os.PathLike[str],
    *,
    workers: int = 2,
    view_trials: Sequence[int] = (),
    rerun: bool = False,
) -> dict[str, Any]:
    """Run, summarise and report one method; returns the summary as JSON-able dict.

    Each trial in ``view_trials`` is kept whole in ``out/view/<method>_trial<i>.npz`` (per-step log,
    camera frames at 10 fps, the demos' force band; :mod:`fp2.evaluation.view_record`) with an mp4 of
    it beside (cameras | force vs band with a time cursor); ``rerun`` also writes a rerun ``.rrd`` per
    viewed trial (trial 0 when ``view_trials`` is empty)."""
    from fp2.evaluation.plots import plot_failure_bars, plot_force_profiles
    from fp2.evaluation.records import save_trials, summarize
    from fp2.evaluation.report import write_metrics, write_summary

    out = Path(out)
    if rerun:
        from fp2.evaluation.rerun_log import require_rerun

        require_rerun()  # before any trial runs
        view_trials = tuple(view_trials) or (0,)
    check_run(spec)
    if spec.method not in WITHOUT_FP2:  # name the π_F variant that runs (None picks fp2 or the only one)
        spec = replace(spec, policy_variant=spec.run.force_policy(spec.policy_variant)[0])
    views: dict[int, ViewRecord] = {}
    with collect_warnings(skip=(SAFETY_LOGGER,)) as warns:
        results = run_trials(spec, trials, seed, workers=workers, view_trials=view_trials, views=views)
        out.mkdir(parents=True, exist_ok=True)  # only now: a failed run leaves no empty --out
        demos = demo_forces(spec.run, spec.task)
        summary = summarize(results, demos)
    warnings = merge(warns, *(r.warnings for r in results))
    name = results[0].method
    save_trials(out / f"trials_{_safe(name)}", results)
    write_metrics(out, {name: summary}, extra={**eval_record(spec, trials, seed), "warnings": warnings})
    cr_task = score_metric(spec.task) == "CR"
    write_summary(out, {name: summary}, title=f"{spec.task}: {name}", cr_task=cr_task)
    if warnings:
        with (out / "summary.md").open("a") as f:
            f.write("\n## Warnings\n\n" + "".join(f"- {w}\n" for w in warnings))
    plot_force_profiles(
        out / f"force_{_safe(name)}.png", demos, {name: results}, title=f"{spec.task}: {name}"
    )
    plot_failure_bars(out / f"failures_{_safe(name)}.png", {name: summary}, title=f"{spec.task}: outcomes")
    viewed = _write_views(out, name, views, demos, rerun=rerun)
    if viewed:
        with (out / "summary.md").open("a") as f:
            f.write("\n## Viewing\n\n" + "".join(f"- {p}\n" for p in viewed))
    return {**summary.to_json(), "warnings": warnings} | ({"views": viewed} if viewed else {})


def score_metric(task: str) -> str:
    """``"CR"`` where a trial's score is a completion fraction (wipe_curve), else ``"SR"`` (1/0)."""
    return "CR" if task == "wipe_curve" else "SR"


def eval_record(spec: EvalSpec, trials: int, seed: int) -> dict[str, Any]:
    """What ran, beside the metrics in ``metrics.json`` (``fp2 report`` builds the paper's tables from it):
    task, its score (SR or CR), test-world seeds, held-out ``variant`` (None: the seen object), the eval
    ``method``, the trained π_F variant that ran (None without one), the stage-1 backend and whether it reads
    the wrench (None: a stage-1 output written before fp2 recorded it)."""
    from fp2.training.rfm_stages import read_adapted_header

    header = read_adapted_header(spec.run.adapted)
    return {
        "task": spec.task,
        "score": score_metric(spec.task),
        "seed": seed,
        "trials": trials,
        "variant": spec.variant,
        "eval_method": spec.method,
        "policy_variant": spec.policy_variant if spec.method in ("fp2", "regen") else None,  # a trained π_F
        "backend": header["backend"],
        "rfm_reads_wrench": header.get("reads_wrench"),
    }


def _write_views(
    out: Path, name: str, views: dict[int, ViewRecord], demos: Sequence[np.ndarray], *, rerun: bool
) -> list[str]:
    """The viewed trials' records, mp4s and (``rerun``) .rrd files under ``out/view``; their paths
    relative to ``out``."""
    from fp2.evaluation.plots import force_norm_band
    from fp2.evaluation.view_video import write_view_mp4

    band = force_norm_band(demos) if len(demos) >= 2 else None
    written: list[Path] = []
    for trial, view in sorted(views.items()):
        record = replace(view, band_n=band)
        stem = out / "view" / f"{_safe(name)}_trial{trial}"
        written += [record.save(stem.with_suffix(".npz")), write_view_mp4(record, stem.with_suffix(".mp4"))]
        if rerun:
            from fp2.evaluation.rerun_log import log_to_rerun

            written.append(log_to_rerun(record, stem.with_suffix(".rrd")))
    return [str(p.relative_to(out)) for p in written]


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)

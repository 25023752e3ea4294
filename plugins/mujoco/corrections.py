"""On-policy corrections (``fp2 corrections``): a trained stack's own sim rollouts, labelled by the regulator.

π_F trained on demos alone sees only the states the demo expert visited. Where its own outputs lead
elsewhere — a push that stalls below a latch's detent, a slide that loses the box edge — the demos hold no
label, and a π_F that reads the wrench can settle on "command what you measure", a fixed point of the demo
data (the measured wrench tracks the commanded one there). DAgger's answer (Ross et al., 2011): run the
learner, ask the expert what it would have done in every state the learner reached, add those labels, retrain.

Here the expert is the task's feedback-only regulator (:mod:`fp2_plugins.mujoco.regulation`): it is built
from the visible world and reads only measured wrench, proprio and time — what an operator correcting the
robot by hand can know — so it can label any visited state, and nothing unobservable leaks into π_F's
targets. Each episode of the stack (π_F's (Σ, S, Ŵ) executed) is recorded as a dataset frame per 50 Hz step
exactly like a demo (images, state, wrench, twist, ``action`` = the reference pose the runtime sent) with
``expert.*`` = the regulator's (Σ, S, Ŵ) for that state; failed episodes are kept (they hold the states
that need correcting). The labels are written beside the dataset (``fp2_labels/``, source ``expert``, no
lead: the regulator answers for the state at hand), so stages 2 and 3 train on demos + corrections
unchanged. Sim only: a real robot's equivalent is an operator's interventions.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fp2.datasets import FP2_META_FILE, DemoWriter

CORRECTION_SEED = 50_000
"""Default first world seed: apart from the demos' (0 …) and the test worlds' (100 000 …)."""


def record_corrections(
    run: Any,
    task: str,
    episodes: int,
    out: str | os.PathLike[str],
    *,
    seed: int = CORRECTION_SEED,
    policy_variant: str | None = None,
    image_size: int = 64,
    overrides: Sequence[str] = (),
    variant: str | None = None,
    workers: int = 2,
    progress: Callable[[int], None] | None = None,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Roll out ``run``'s FP2 stack (a :class:`~fp2.evaluation.run_layout.RunLayout` or run directory) for
    ``episodes`` worlds (seeds ``seed`` …) of ``task`` in ``workers`` processes and write them,
    regulator-labelled, to ``out`` (episode order = seed order)."""
    from fp2.evaluation.run_layout import RunLayout, load_run
    from fp2.labels import label_config_for, label_dataset
    from fp2_plugins.mujoco.demos import sim_dataset_features
    from fp2_plugins.mujoco.tasks import make_task_env

    if episodes < 1:
        raise ValueError(f"--episodes: expected >= 1, got {episodes}")
    layout = run if isinstance(run, RunLayout) else load_run(run)
    label_config = label_config_for(task)
    probe = make_task_env(task, tuple(overrides), variant, render_images=False)
    try:
        features = sim_dataset_features(probe, task, image_size)
    finally:
        probe.close()
    job = _Job(layout, task, policy_variant, image_size, tuple(overrides), variant)
    seeds = [seed + i for i in range(episodes)]
    rows: list[dict[str, Any]] = []
    with ExitStack() as stack:
        writer = stack.enter_context(
            DemoWriter(out, features=features, fps=50, robot_type="fp2_sim_panda", overwrite=overwrite)
        )
        if workers <= 1 or episodes == 1:
            _init_worker(job)
            done: Iterator[tuple[dict[str, Any], list[dict[str, Any]]]] = map(_record_episode, seeds)
        else:
            ctx = mp.get_context("spawn")  # fork after torch/MuJoCo init is unsafe
            pool = stack.enter_context(
                ctx.Pool(min(workers, episodes), initializer=_init_worker, initargs=(job,))
            )
            done = pool.imap(_record_episode, seeds)  # in seed order, computed ahead in parallel
        for i, (row, frames) in enumerate(done):
            for frame in frames:
                writer.add_frame(frame)
            writer.save_episode()
            rows.append(row)
            if progress is not None:
                progress(i)
    labels = label_dataset(out, label_config, lead=False, source="expert")
    result = {
        "task": task,
        "kind": "corrections",
        "variant": variant,
        "overrides": list(overrides),
        "episodes": episodes,
        "seeds": seeds,
        "policy_variant": layout.force_policy(policy_variant)[0],
        "run": list(dict.fromkeys(layout.paths())),  # each artefact once (the demos may be listed twice)
        "success_rate": float(np.mean([r["success"] for r in rows])),
        "mean_score": float(np.mean([r["score"] for r in rows])),
        "episodes_detail": rows,
        "labels": str(labels),
        "out": str(Path(out)),
    }
    (Path(out) / "meta" / FP2_META_FILE).write_text(json.dumps(result, indent=2) + "\n")
    return result


@dataclass(frozen=True)
class _Job:
    run: Any  # RunLayout
    task: str
    policy_variant: str | None
    image_size: int
    overrides: tuple[str, ...]
    variant: str | None


_WORKER: dict[str, Any] = {}


def _init_worker(job: _Job) -> None:
    # A start-up error is kept and raised by every episode, so it ends the recording at once; an
    # initializer that raises would make the pool respawn the worker forever (as in fp2.evaluation.run_eval).
    import torch

    from fp2.evaluation.rollout import load_policy_stack
    from fp2.plugins import get_plugin_manager

    torch.set_num_threads(1)
    _WORKER.clear()
    _WORKER["job"] = job
    try:
        _WORKER["instruction"] = get_plugin_manager().task(job.task).instruction
        _WORKER["stack"] = load_policy_stack(job.run, task=job.task, policy_variant=job.policy_variant)
    except Exception as e:
        _WORKER["error"] = e


def _record_episode(seed: int) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """One episode of the worker's stack: its outcome row and its dataset frames."""
    from fp2.evaluation.rollout import roll_out
    from fp2_plugins.mujoco.demos import dataset_frame
    from fp2_plugins.mujoco.regulated_robot import RegulatedStep
    from fp2_plugins.mujoco.rollouts import twist_in_tcp_frame

    if "error" in _WORKER:
        raise _WORKER["error"]
    job: _Job = _WORKER["job"]
    frames: list[dict[str, Any]] = []

    def add(step: RegulatedStep) -> None:
        obs, c = step.observation, step.command
        command = step.regulation.pack(np.asarray(c.pose_ref), gripper=float(c.gripper))
        twist = twist_in_tcp_frame(step.tcp_twist_base, np.asarray(obs["agent_pos"])[3:7])
        frame = dataset_frame(obs, twist, command, float(c.gripper), step.phase, _WORKER["instruction"])
        frames.append(
            {k: np.array(v, copy=True) if isinstance(v, np.ndarray) else v for k, v in frame.items()}
        )

    log = roll_out(job.task, _WORKER["stack"], seed=seed, image_size=job.image_size, overrides=job.overrides,
                   variant=job.variant, corrections=add)  # fmt: skip
    robot = log.meta.get("robot", {})
    row = {
        "seed": seed,
        "success": bool(robot.get("success", False)),
        "score": float(robot.get("score", 0.0)),
        "failure_category": robot.get("failure_category"),
        "steps": len(log),
    }
    return row, frames


__all__ = ["CORRECTION_SEED", "record_corrections"]

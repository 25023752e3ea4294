"""A trained run as a policy stack, and one sim episode of it: what ``fp2 eval`` runs per trial, and the
Python API's entry points (``fp2.load_policy_stack``, ``fp2.roll_out``)::

    import fp2
    run = fp2.load_run("runs/peg")                      # or load_run(force_policy="runs/s3")
    stack = fp2.load_policy_stack(run, task="insert_peg")
    log = fp2.roll_out("insert_peg", stack, seed=100_000)
    log.meta["robot"]["success"], log.steps["measured_wrench_tcp"]   # (T, 6) N / N m, TCP frame
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fp2.evaluation.run_layout import RunLayout, load_run

if TYPE_CHECKING:
    from fp2.evaluation.frames import FrameRecorder
    from fp2.runtime import EpisodeLog, PolicyStack
    from fp2_plugins.mujoco.regulated_robot import RegulatedStep

METHOD_MODES: dict[str, str] = {
    "foundation": "foundation_only",
    "fp2": "fp2",
    "regen": "regen",
    "regulator": "regulator",  # the RFM with the sim task's regulator in place of π_F (the runtime bound)
}
"""Evaluation method → :class:`fp2.runtime.RuntimeConfig` mode."""
WITHOUT_FP2 = ("foundation", "regulator")
"""Methods that run the RFM without ψ and π_F."""


def _layout(run: RunLayout | str | os.PathLike[str]) -> RunLayout:
    return run if isinstance(run, RunLayout) else load_run(run)


def task_instruction(task: str) -> str:
    """The language instruction of a registered task (what the RFM is told)."""
    from fp2.plugins import get_plugin_manager

    return get_plugin_manager().task(task).instruction


def load_policy_stack(
    run: RunLayout | str | os.PathLike[str],
    *,
    task: str | None = None,
    instruction: str | None = None,
    with_fp2: bool = True,
    policy_variant: str | None = None,
) -> PolicyStack:
    """The frozen adapted RFM (+ ψ and π_F unless ``with_fp2=False``) of ``run``; the RFM's instruction
    is ``instruction``, else ``task``'s sim instruction."""
    from fp2.compressor import load_compressor
    from fp2.force_policy import load_force_policy
    from fp2.runtime import PolicyStack
    from fp2.training.rfm_stages import load_adapted_backend

    layout = _layout(run)
    text = instruction if instruction is not None else (task_instruction(task) if task else "")
    backend = load_adapted_backend(layout.adapted)
    if not with_fp2:
        return PolicyStack(backend, instruction=text)
    compressor = load_compressor(Path(layout.require_compressor()) / "compressor").eval()
    policy = load_force_policy(layout.force_policy(policy_variant)[1]).eval()
    return PolicyStack(backend, compressor, policy, instruction=text)


def roll_out(
    task: str,
    stack: PolicyStack,
    *,
    seed: int = 0,
    method: str = "fp2",
    image_size: int = 64,
    overrides: Sequence[str] = (),
    variant: str | None = None,
    latency_s: float | None = None,
    frames: FrameRecorder | None = None,
    corrections: Callable[[RegulatedStep], None] | None = None,
) -> EpisodeLog:
    """One full-length episode of sim ``task`` (world seed ``seed``, ``k=v`` task ``overrides``, held-out
    ``variant``) under ``stack`` in deterministic sim time; ``method`` is a key of :data:`METHOD_MODES`.
    ``frames`` (optional) keeps camera images at its own rate for viewing the episode afterwards.
    ``method="regulator"``: the task's feedback-only regulator sends (Σ, S, Ŵ) in place of π_F (the
    runtime bound, :mod:`fp2_plugins.mujoco.regulated_robot`); ``corrections`` (optional) receives every
    step with the regulator's answer for the state reached, whatever ``method`` sends."""
    from fp2.robots.sim import TaskEnvRobot
    from fp2.runtime import RuntimeConfig, run_episode
    from fp2_plugins.mujoco.tasks import make_task_env

    if method not in METHOD_MODES:
        raise ValueError(f"method {method!r}: expected one of {sorted(METHOD_MODES)}")
    env = make_task_env(task, tuple(overrides), variant, render_images=True, image_size=image_size)
    policy = stack.force_policy
    history = policy.config.history_steps if policy is not None else RuntimeConfig().history_steps
    config = replace(
        RuntimeConfig(),
        mode=METHOD_MODES[method],
        clock="sim",
        rfm_latency_s=latency_s,
        history_steps=history,
    )
    robot: Any = TaskEnvRobot(env)
    if method == "regulator" or corrections is not None:
        from fp2_plugins.mujoco.regulated_robot import RegulatedRobot

        robot = RegulatedRobot(robot, on_step=corrections)
    try:
        return run_episode(
            robot if frames is None else frames.wrap(robot),
            stack,
            config,
            duration_s=env.config.episode_steps * robot.period_s,
            seed=seed,
        )
    finally:
        robot.close()


def demo_forces(run: RunLayout | str | os.PathLike[str], task: str) -> list[np.ndarray]:
    """The demos' measured 3-D force (T, 3) N, TCP frame, per episode: the NFE reference band of ``task``."""
    from fp2.datasets import load_episode_arrays

    return [
        ep["observation.wrench"][:, :3]
        for root in _layout(run).demos_for(task)
        for ep in load_episode_arrays(root, keys=("observation.wrench",))
    ]

"""Record scripted-expert demonstrations of a task as a LeRobotDataset v3 (``fp2 demos``)."""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fp2.datasets import FP2_META_FILE, DemoWriter, demo_features
from fp2_plugins.mujoco.rollouts import StepRecord, expert_label_features, run_expert
from fp2_plugins.mujoco.task_env import CAMERAS


def dataset_frame(
    observation: dict[str, Any],
    twist_tcp: np.ndarray,
    command: np.ndarray,
    gripper: float,
    phase: int,
    instruction: str,
) -> dict[str, Any]:
    """One dataset frame of a sim step: the env ``observation`` before it (pixels, agent_pos, wrench), the
    measured TCP twist (6,) in the TCP frame, the (26,) ``command`` of the step — its reference pose and
    ``gripper`` become ``action``, its (Σ, S, Ŵ) the ``expert.*`` features — and the regulator's phase."""
    frame: dict[str, Any] = {f"observation.images.{cam}": observation["pixels"][cam] for cam in CAMERAS}
    frame.update(
        {
            "observation.state": observation["agent_pos"],
            "observation.wrench": observation["wrench"],
            "observation.twist": twist_tcp,
            "action": np.concatenate([command[:7], [gripper]]).astype(np.float32),
            "task": instruction,
            **expert_label_features(command, phase),
        }
    )
    return frame


def sim_dataset_features(env: Any, task: str, image_size: int) -> dict[str, dict[str, Any]]:
    """The features of a dataset recorded in ``env`` (:func:`fp2.datasets.demo_features` + the env's wrench
    sensor description)."""
    features = demo_features(CAMERAS, (image_size, image_size), task=task)
    features["observation.wrench"]["info"] = {
        **features["observation.wrench"]["info"],
        **env.wrench_feature_info(),
    }
    return features


def record_demos(
    task: str,
    episodes: int,
    out: str | os.PathLike[str],
    *,
    seed: int = 0,
    variant: str | None = None,
    overrides: Sequence[str] = (),
    image_size: int = 64,
    max_attempts_factor: int = 3,
    progress: Callable[[int, int], None] | None = None,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Write ``episodes`` successful expert episodes (seeds ``seed``, ``seed + 1``, ...) to ``out``.

    Like a teleoperator, failed attempts are discarded and the next seed is tried, up to
    ``max_attempts_factor × episodes`` attempts. ``action`` is the expert's *commanded* reference pose
    (+ gripper command), as lerobot records a leader arm's command: the camera-only plan, so the RFM's
    training target carries no motion that depends on the world's unobservable part (the compliant
    millimetres the force axes absorbed show up in ``observation.state``, not in ``action``).
    """
    from fp2.plugins import get_plugin_manager
    from fp2_plugins.mujoco.tasks import make_task_env

    if episodes < 1:
        raise ValueError(f"--episodes: expected >= 1, got {episodes}")
    instruction = get_plugin_manager().task(task).instruction
    env = make_task_env(task, overrides, variant, render_images=True, image_size=image_size)
    features = sim_dataset_features(env, task, image_size)
    saved, attempts, seeds, failed = 0, 0, [], []
    try:
        with DemoWriter(
            out, features=features, fps=50, robot_type="fp2_sim_panda", overwrite=overwrite
        ) as writer:

            def add(rec: StepRecord) -> None:
                writer.add_frame(
                    dataset_frame(
                        rec.observation, rec.twist_tcp, rec.command, rec.gripper, rec.phase, instruction
                    )
                )

            while saved < episodes and attempts < max_attempts_factor * episodes:
                s = seed + attempts
                attempts += 1
                episode = run_expert(env, s, on_step=add)
                if episode.success:
                    writer.save_episode()
                    saved += 1
                    seeds.append(s)
                else:
                    writer.discard_episode()
                    failed.append(s)
                if progress is not None:
                    progress(saved, attempts)
            if saved < episodes:
                raise RuntimeError(
                    f"task {task}: the expert succeeded in only {saved} of {attempts} attempts; "
                    f"wanted {episodes} episodes (failed seeds {failed[:10]})"
                )
    finally:
        env.close()
    result = {
        "task": task,
        "variant": variant,
        "overrides": list(overrides),
        "episodes": saved,
        "attempts": attempts,
        "seeds": seeds,
        "out": str(Path(out)),
    }
    # The whole recording recipe (the task alone also sits in the wrench feature's info, which survives
    # lerobot's dataset tools).
    (Path(out) / "meta" / FP2_META_FILE).write_text(json.dumps(result, indent=2) + "\n")
    return result

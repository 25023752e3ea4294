"""FP2's decomposition per task: camera-only plan + feedback-only regulator, and the regulation bound."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from fp2_plugins.mujoco.regulation import Measurement, RegulatedTask, Regulation
from fp2_plugins.mujoco.rollouts import sim_check
from fp2_plugins.mujoco.sim_robot import SimArm
from fp2_plugins.mujoco.task_env import TaskEnv
from fp2_plugins.mujoco.tasks import TASKS, make_task_env


def _regulated_tasks() -> list[str]:
    out = []
    for name in TASKS:
        env = make_task_env(name, render_images=False, episode_steps=5)
        try:
            if isinstance(env, RegulatedTask):
                out.append(name)
        finally:
            env.close()
    return out


REGULATED = _regulated_tasks()


def _measurements(n: int, rng: np.random.Generator, start: np.ndarray) -> list[Measurement]:
    """A synthetic 50 Hz stream: a TCP drifting down from ``start`` with random wrench readings."""
    out = []
    for k in range(n):
        pose = start.copy()
        pose[2] -= 0.002 * k
        wrench = rng.normal(0.0, 3.0, 6)
        out.append(Measurement(0.02 * (k + 1), pose, rng.normal(0.0, 0.01, 6), wrench, wrench, 1.0))
    return out


def _holds_sim_objects(obj: object) -> bool:
    """Whether `obj`'s attributes (one level, and inside containers) reach the env, arm or MuJoCo data."""
    forbidden = (TaskEnv, SimArm, mujoco.MjData, mujoco.MjModel)
    values = list(vars(obj).values())
    for v in values:
        items = list(v.values()) if isinstance(v, dict) else list(v) if isinstance(v, list | tuple) else [v]
        if any(isinstance(x, forbidden) for x in items):
            return True
    return False


@pytest.mark.parametrize("task", REGULATED)
def test_regulator_reads_only_the_visible_world_and_measurements(task: str) -> None:
    env = make_task_env(task, render_images=False)
    try:
        env.reset(seed=11)
        world = env.visible_world()
        assert dataclasses.is_dataclass(world) and type(world).__dataclass_params__.frozen
        regulator_a = env.make_regulator()
        start = env.arm.tcp_pose()
        env.reset(seed=11, options={"perturb_seed": 12345})  # same visible part, hidden part re-drawn
        assert env.visible_world() == world
        regulator_b = env.make_regulator()
        env.reset(seed=12)
        assert env.visible_world() != world
    finally:
        env.close()
    assert not _holds_sim_objects(regulator_a)
    stream = _measurements(60, np.random.default_rng(0), start)
    for m in stream:
        a, b = regulator_a.act(m, start), regulator_b.act(m, start)
        assert isinstance(a, Regulation)
        for x, y in zip(
            (a.sigma_rel, a.selection, a.wrench), (b.sigma_rel, b.selection, b.wrench), strict=True
        ):
            np.testing.assert_array_equal(x, y)
        assert regulator_a.phase == regulator_b.phase


def test_insert_peg_needs_force_and_the_regulator_reaches_the_bound() -> None:
    """Per-trial rates measured over 20 worlds (seed 777): expert 1.0, replay 0.05, bound 1.0; these limits
    leave several trials of margin on 8 worlds."""
    out = sim_check("insert_peg", trials=8, seed=900)
    assert out["expert_success_rate"] >= 0.75, out
    assert out["regulation_bound_success_rate"] >= 0.75, out
    assert out["replay_success_rate"] <= 0.5, out


# Measured with `fp2 sim-check --task T --trials 20 --seed 777`: insert_ev_charger and flip_box expert 1.0,
# replay 0.0, bound 1.0 (success rates); wipe_curve 1.0, 0.0, 1.0 (mean completion). One failure in five
# is allowed.
BOUND_METRIC = {"flip_box": "success_rate", "insert_ev_charger": "success_rate", "wipe_curve": "mean_score"}


@pytest.mark.parametrize("task", sorted(BOUND_METRIC))
def test_task_needs_force_and_its_regulator_reaches_the_bound(task: str) -> None:
    key = BOUND_METRIC[task]
    out = sim_check(task, trials=5, seed=900)
    assert out[f"expert_{key}"] >= 0.8, out
    assert out[f"regulation_bound_{key}"] >= 0.8, out
    assert out[f"replay_{key}"] <= 0.4, out

"""The press_table task, built through the installed entry point as FP2 finds any task plugin."""

from __future__ import annotations

import numpy as np
import pytest

from fp2.plugins import FP2PluginManager


def make_env(*overrides: str, **kwargs):
    spec = FP2PluginManager().task("press_table")  # found via the installed entry point
    return spec.factory(overrides, render_images=False, **kwargs)


def run(env, seed: int, *, position_only: bool = False) -> bool:
    from fp2_plugins.mujoco.command import pack_command

    env.reset(seed=seed)
    for _ in range(env.task_config.episode_steps):
        if position_only:  # the camera-only plan with S = 0: no force feedback
            action = pack_command(env.plan_pose(env.episode_time_s))
        else:
            action = env.expert_action()
        env.step(action)
    return env.is_success()


def test_registered_through_entry_point_with_its_distribution():
    rows = {r.spec.name: r for r in FP2PluginManager().list("task")}
    assert rows["press_table"].distribution == "fp2-example-task"


def test_expert_presses_and_holds_the_force():
    env = make_env()
    try:
        # Margin for CPU-dependent sim outcomes: 20 of 20 seeds succeeded here; this allows one miss in 5.
        assert sum(run(env, seed) for seed in range(5)) >= 4
        fz = env.arm.wrench_tcp()[2]
        assert abs(fz - env.task_config.target_force_n) <= env.task_config.band_n
    finally:
        env.close()


def test_the_camera_only_plan_alone_fails_force_is_needed():
    env = make_env()
    try:
        assert sum(run(env, seed, position_only=True) for seed in range(3)) == 0
        assert env.failure_category() == "excess_force_jam"
    finally:
        env.close()


def test_overrides_and_variant_reach_the_config():
    env = make_env("target_force_n=6.0", episode_steps=20)
    try:
        assert env.task_config.target_force_n == 6.0 and env.task_config.episode_steps == 20
        obs, info = env.reset(seed=0)
        assert obs["agent_pos"].shape == (8,) and obs["wrench"].shape == (6,)
        assert info["task_state"]["table_z_m"] == pytest.approx(env.true_z)
    finally:
        env.close()
    soft = FP2PluginManager().task("press_table").factory(variant="soft_press", render_images=False)
    try:
        assert soft.task_config.target_force_n == 5.0
        assert np.isfinite(soft.reset(seed=1)[0]["wrench"]).all()
    finally:
        soft.close()

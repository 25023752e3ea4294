"""The privileged ``oracle`` backend, through the plugin path like every backend, and its camera plan."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from fp2.config import ConfigError
from fp2.evaluation.run_eval import RUN_FILE, EvalSpec, evaluate
from fp2.plugins import get_plugin_manager
from fp2.robots.sim import TaskEnvRobot
from fp2.runtime import PolicyStack, RuntimeConfig, run_episode
from fp2.training.compressor_stage import CompressorStageConfig, train_compressor_stage
from fp2.training.force_policy_stage import ForcePolicyStageConfig, train_force_policy_stage
from fp2.training.loop import TrainConfig
from fp2.training.rfm_stages import AdaptConfig, adapt_backend, load_adapted_backend
from fp2_plugins.mujoco.camera_plan import CameraPlan, record_camera_plan
from fp2_plugins.mujoco.rollouts import run_expert
from fp2_plugins.mujoco.tasks import make_task_env


def _oracle(**kw):  # type: ignore[no-untyped-def]
    return get_plugin_manager().backend("oracle").factory(**kw)


def test_listed_as_privileged_through_its_entry_point() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "fp2.cli.app", "plugins", "--json"], capture_output=True, text=True, check=True
    )
    rows = {b["name"]: b for b in json.loads(out.stdout)["backend"]}
    assert "PRIVILEGED" in rows["oracle"]["description"]
    assert rows["oracle"]["plugin"] == "oracle"


def test_chunk_is_the_plan_and_save_load_is_exact(tmp_path: Path) -> None:
    oracle = _oracle(tiny=True)
    poses = np.tile([0.5, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0], (100, 1))
    poses[:, 2] -= 0.001 * np.arange(100)  # 1 mm per 20 ms step
    plan = CameraPlan(poses, np.ones(100), 0.02)
    batch = oracle.make_fake_batch(1)
    del batch["action"], batch["timestamp"]
    batch.update({"privileged.camera_plan": plan, "privileged.time_s": 0.5})
    out = oracle.infer(batch)
    expected = plan.sample(0.5 + np.arange(oracle.chunk_length) * oracle.action_period_s)
    np.testing.assert_allclose(out.actions[0].numpy(), expected, atol=1e-6)
    assert out.tokens.shape == (1, 2 * 2 * 2 + 2 + oracle.chunk_length, oracle.token_dim)
    assert oracle.num_forward_calls == 1
    oracle.save(tmp_path / "o")
    again = _oracle(checkpoint=str(tmp_path / "o"))
    torch.testing.assert_close(again.infer(batch).tokens, out.tokens, rtol=0, atol=0)
    dataset_batch = oracle.make_fake_batch(2)  # a dataset frame: its own action chunk is the plan
    torch.testing.assert_close(oracle.infer(dataset_batch).actions, dataset_batch["action"])
    with pytest.raises(ValueError, match="privileged"):
        oracle.infer({k: v for k, v in dataset_batch.items() if k != "action"})


def test_camera_plan_is_the_same_in_every_hidden_draw_of_a_world() -> None:
    env = make_task_env("insert_peg", render_images=False)
    try:
        plan = record_camera_plan(env, 5)
        other = run_expert(env, 5, 424242).reference_poses
    finally:
        env.close()
    n = min(len(plan.poses), len(other))
    assert n > 100
    np.testing.assert_allclose(plan.poses[:n], other[:n], atol=1e-6)


def test_a_robot_without_privileged_observations_is_refused() -> None:
    class NoPrivileges:
        period_s = 0.02

    with pytest.raises(ConfigError, match="privileged"):
        from fp2.runtime.core import RuntimeCore

        config = replace(RuntimeConfig(), mode="foundation_only")
        RuntimeCore(NoPrivileges(), PolicyStack(_oracle(tiny=True)), config)  # type: ignore[arg-type]


def test_oracle_alone_reaches_the_hole_and_runs_through_stages_and_eval(tmp_path: Path) -> None:
    from fp2_plugins.mujoco.demos import record_demos

    env = make_task_env("insert_peg", render_images=False, image_size=32)
    robot = TaskEnvRobot(env)
    try:
        cfg = replace(RuntimeConfig(), mode="foundation_only", clock="sim")
        log = run_episode(robot, PolicyStack(_oracle(tiny=True)), cfg, duration_s=4.0, seed=100_000)
    finally:
        robot.close()
    assert log.meta["robot"]["reached_contact_phase"]

    demos = tmp_path / "demos"
    record_demos("insert_peg", 2, demos, seed=0, image_size=32)
    few = TrainConfig(steps=2, batch_size=2)
    s1 = adapt_backend(
        "oracle", None, [demos], tmp_path / "s1", config=AdaptConfig(train=few), show_progress=False
    )
    assert s1.steps == 0 and load_adapted_backend(tmp_path / "s1").name == "oracle"
    cache_cfg = CompressorStageConfig(latent_dim=16, num_heads=2, decoder_dim=16, train=few)
    train_compressor_stage(tmp_path / "s1", [demos], tmp_path / "s2", config=cache_cfg, show_progress=False)
    policy_cfg = ForcePolicyStageConfig(history_steps=10, train=few)
    train_force_policy_stage(
        tmp_path / "s2", [demos], tmp_path / "s3", config=policy_cfg, show_progress=False
    )
    # The diagnostic label source: the sim expert's own commands instead of labels recovered from the wrench.
    from fp2.datasets import load_episode_arrays
    from fp2.labels import label_config_for
    from fp2.labels.expert import EXPERT_KEYS, expert_labels

    episode = load_episode_arrays(demos, keys=EXPERT_KEYS)[0]
    labels = expert_labels(episode, label_config_for("insert_peg"))
    pushed = labels.mask_pre_lead[:, 2] > 0
    assert pushed.any() and np.allclose(labels.wrench_pre_lead[pushed], episode["expert.wrench"][pushed])
    assert not labels.wrench_pre_lead[~labels.contact].any()
    expert_cfg = replace(policy_cfg, label_source="expert")
    train_force_policy_stage(
        tmp_path / "s2", [demos], tmp_path / "s3x", config=expert_cfg, show_progress=False
    )
    assert (tmp_path / "s3x" / "report.json").exists()
    with pytest.raises(ConfigError, match="label_source"):
        replace(policy_cfg, label_source="teleop")
    layout = {"task": "insert_peg", "demos": {"insert_peg": str(demos)}, "adapted": "s1", "compressor": "s2",
              "force_policies": {"fp2": "s3"}}  # fmt: skip
    (tmp_path / RUN_FILE).write_text(json.dumps(layout))
    spec = EvalSpec("insert_peg", str(tmp_path), "fp2", image_size=32, overrides=("episode_steps=30",))
    assert evaluate(spec, 1, 100_000, tmp_path / "eval", workers=1)["trials"] == 1

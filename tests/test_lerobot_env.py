"""FP2's tasks in lerobot's own eval loop: a tiny lerobot policy runs through ``lerobot_eval.eval_policy``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("lerobot")


def test_importing_the_tasks_package_registers_the_gym_ids() -> None:
    import fp2_plugins.mujoco.tasks  # noqa: F401
    from fp2_plugins.mujoco.task_catalog import TASKS

    assert all(entry.gym_id in gym.registry for entry in TASKS.values())
    env = gym.make("fp2/InsertPeg-v0", action_view="pose", render_images=False, episode_steps=3)
    obs, _ = env.reset(seed=0)
    assert env.action_space.shape == (8,) and obs["agent_pos"].shape == (8,)
    hold = np.concatenate([obs["agent_pos"][:7], [1.0]])  # the reached pose as the next target
    for _ in range(3):
        obs, _, terminated, truncated, _ = env.step(hold)
    assert truncated and not terminated
    np.testing.assert_allclose(obs["agent_pos"][:3], hold[:3], atol=5e-3)
    with pytest.raises(ValueError, match=r"action: expected shape \(8,\)"):
        env.step(np.zeros(26))
    env.close()
    assert gym.make("fp2/InsertPeg-v0", render_images=False).action_space.shape == (26,)


def test_fp2_env_config_is_in_lerobots_registry_and_checks_the_task() -> None:
    from lerobot.envs.configs import EnvConfig
    from lerobot.envs.factory import make_env_config

    import fp2_plugins.lerobot_env  # noqa: F401

    assert "fp2" in EnvConfig.get_known_choices()
    cfg = make_env_config("fp2", task="wipe_curve", image_size=32)
    assert cfg.gym_id == "fp2/WipeCurve-v0"
    assert set(cfg.features) == {"action", "agent_pos", "pixels/global", "pixels/wrist"}
    with pytest.raises(ValueError, match=r"env\.task='peg': expected one of"):
        make_env_config("fp2", task="peg")


def test_tiny_act_policy_runs_in_lerobot_eval_loop() -> None:
    from lerobot.envs.factory import make_env, make_env_config, make_env_pre_post_processors
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_eval import eval_policy, rollout

    import fp2_plugins.lerobot_env  # noqa: F401

    steps = 4
    env_cfg = make_env_config("fp2", task="insert_peg", episode_length=steps, image_size=32)
    vec = make_env(env_cfg, n_envs=1)["fp2"][0]
    torch.manual_seed(0)
    policy_cfg = ACTConfig(
        dim_model=32,
        n_heads=2,
        dim_feedforward=64,
        n_encoder_layers=1,
        n_decoder_layers=1,
        chunk_size=steps,
        n_action_steps=steps,
        use_vae=False,
        pretrained_backbone_weights=None,
        device="cpu",
    )
    policy = make_policy(policy_cfg, env_cfg=env_cfg)
    # Normalisation stats centred on the start pose, 5 mm wide: the random policy stays near it.
    obs, _ = vec.reset(seed=0)
    home = torch.as_tensor(obs["agent_pos"][0])
    pose_stats = {"mean": home, "std": torch.full((8,), 5e-3)}
    stats = {"observation.state": pose_stats, "action": pose_stats}
    pre, post = make_pre_post_processors(policy_cfg, dataset_stats=stats)
    env_pre, env_post = make_env_pre_post_processors(env_cfg, policy_cfg)

    data = rollout(vec, policy, env_pre, env_post, pre, post, seeds=[0])
    assert data["action"].shape == (1, steps, 8)
    assert bool(data["done"][0, -1]) and not bool(data["done"][0, 0])
    assert (data["action"][0, :, :3] - home[:3]).abs().max() < 0.1  # metres, de-normalised around home

    info = eval_policy(vec, policy, env_pre, env_post, pre, post, n_episodes=2, start_seed=0)
    assert [e["seed"] for e in info["per_episode"]] == [0, 1]
    assert 0.0 <= info["aggregated"]["pc_success"] <= 100.0
    vec.close()

"""``fp2 demos`` datasets, sim-check's expert-vs-replay protocol, and video export."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fp2.datasets import WRENCH_KEY, dataset_task, load_episode_arrays, open_dataset


def test_demos_write_a_dataset_lerobot_reloads_with_wrench_and_stats(tmp_path: Path) -> None:
    from fp2_plugins.mujoco.demos import record_demos

    result = record_demos("insert_ev_charger", 2, tmp_path / "d", seed=0, image_size=16)
    assert result["episodes"] == 2
    ds = open_dataset(tmp_path / "d")
    assert ds.num_episodes == 2 and ds.fps == 50
    for key in (
        "observation.images.global",
        "observation.images.wrist",
        "observation.state",
        WRENCH_KEY,
        "observation.twist",
        "action",
        "expert.frame",
        "expert.mask",
        "expert.wrench",
        "expert.phase",
    ):
        assert key in ds.meta.features, key  # fmt: skip
    assert ds.meta.features[WRENCH_KEY]["info"]["convention"] == "robot_on_environment"
    assert {"mean", "std"} <= set(ds.meta.stats[WRENCH_KEY])
    assert dataset_task(tmp_path / "d") == "insert_ev_charger"
    ep = load_episode_arrays(ds)[0]
    # "action" is the expert's commanded reference (the camera-only plan), not the reached pose.
    from fp2_plugins.mujoco.rollouts import run_expert
    from fp2_plugins.mujoco.tasks import make_task_env

    env = make_task_env("insert_ev_charger", render_images=False)
    try:
        plan = run_expert(env, 0).reference_poses
    finally:
        env.close()
    np.testing.assert_allclose(ep["action"][:, :7], plan, atol=1e-6)
    assert np.abs(ep["action"][:-1, :7] - ep["observation.state"][1:, :7]).max() > 1e-4
    assert ep["expert.mask"].max() == 1.0 and np.abs(ep[WRENCH_KEY][:, :3]).max() > 20.0  # the latch push
    sample = ds[3]
    assert tuple(sample["observation.images.wrist"].shape) == (3, 16, 16) and sample["task"]


def test_sim_check_reports_expert_and_replay_rates() -> None:
    from fp2_plugins.mujoco.rollouts import sim_check

    result = sim_check("insert_ev_charger", 2, 777)
    assert set(result) >= {"task", "trials", "expert_success_rate", "replay_success_rate"}
    assert result["expert_success_rate"] == 1.0 and result["replay_success_rate"] == 0.0
    assert sum(result["replay_failure_categories"].values()) == 2
    json.dumps(result)


def test_video_is_an_mp4(tmp_path: Path) -> None:
    from fp2_plugins.mujoco.video import write_mp4

    frames = [np.full((32, 48, 3), 20 * i, dtype=np.uint8) for i in range(10)]
    path = write_mp4(frames, tmp_path / "v.mp4")
    assert path.stat().st_size > 0 and path.read_bytes()[4:8] == b"ftyp"

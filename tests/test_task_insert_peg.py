"""Insert Peg: scene, seeded resets and unobservable re-draws, gymnasium API, variants, expert vs replay."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from fp2.config import ConfigError
from fp2_plugins.mujoco.cameras import RenderingUnavailableError
from fp2_plugins.mujoco.command import COMMAND_SLICES
from fp2_plugins.mujoco.rollouts import replay_poses, run_expert
from fp2_plugins.mujoco.task_env import FAILURE_CATEGORIES
from fp2_plugins.mujoco.tasks import insert_peg, make_task_env
from fp2_plugins.mujoco.tasks.insert_peg import VARIANTS, InsertPegConfig, make_env
from fp2_plugins.mujoco.tasks.insert_peg_expert import PHASES, HoleGeometry

SEED = 777


def _rendering_available() -> bool:
    env = make_env(render_images=True, image_size=8, episode_steps=2)
    try:
        env.reset(seed=0)
        return True
    except RenderingUnavailableError:
        return False
    finally:
        env.close()


@pytest.fixture(scope="module")
def env() -> insert_peg.InsertPegEnv:
    e = make_env(render_images=False)
    yield e
    e.close()


def test_module_interface_and_geometry() -> None:
    assert insert_peg.INSTRUCTION and insert_peg.DESCRIPTION
    assert {"color", "texture", "stiffness", "geometry", "friction"} <= set(VARIANTS)
    cfg = InsertPegConfig()
    hole = cfg.hole
    assert hole.radius_m - cfg.peg_radius_m == pytest.approx(1.5e-4)  # ≤ 0.2 mm radial clearance
    assert hole.mouth_radius_m - cfg.peg_radius_m < cfg.hole_offset_range_m[0]  # a 1 mm miss rests on the rim
    e = make_env(["hole_depth_m=0.018", "expert.insert_force_n=14"], render_images=False)
    try:
        assert e.task_config.hole_depth_m == 0.018 and e.task_config.expert.insert_force_n == 14.0
        n = e.task_config.ring_segments
        assert len(e._block_geoms) == 3 * n + 5  # wall, rim and chamfer rings + frame and floor
    finally:
        e.close()
    with pytest.raises(ConfigError, match="no_such_key"):
        make_env(["no_such_key=1"], render_images=False)
    with pytest.raises(ValueError, match="variant"):
        make_env(variant="nope", render_images=False)
    with pytest.raises(ValueError, match="peg_length_m"):
        InsertPegConfig(peg_length_m=0.02)
    with pytest.raises(ValueError, match="chamfer"):
        HoleGeometry(radius_m=0.005, depth_m=0.002, chamfer_m=0.003)


def test_reset_is_seeded_and_perturb_seed_redraws_only_the_unobservable(env: insert_peg.InsertPegEnv) -> None:
    obs_a, info_a = env.reset(seed=11)
    obs_b, info_b = env.reset(seed=11)
    np.testing.assert_array_equal(obs_a["agent_pos"], obs_b["agent_pos"])
    np.testing.assert_array_equal(info_a["q"], info_b["q"])
    ts_a, ts_b = info_a["task_state"], info_b["task_state"]
    np.testing.assert_array_equal(ts_a["hole_xy_m"], ts_b["hole_xy_m"])
    offset = np.linalg.norm(ts_a["hole_xy_m"] - ts_a["hole_xy_nominal_m"])
    assert 1e-3 - 1e-9 <= offset <= 2e-3 + 1e-9

    obs_p, info_p = env.reset(seed=11, options={"perturb_seed": 5})
    ts_p = info_p["task_state"]
    np.testing.assert_array_equal(ts_p["hole_xy_nominal_m"], ts_a["hole_xy_nominal_m"])  # the seen world
    np.testing.assert_allclose(obs_p["agent_pos"], obs_a["agent_pos"], atol=1e-6)  # same start
    assert not np.allclose(ts_p["hole_xy_m"], ts_a["hole_xy_m"])
    assert ts_p["friction"] != ts_a["friction"] and ts_p["top_z_m"] != ts_a["top_z_m"]
    assert abs(ts_p["top_z_m"] - ts_a["top_z_m"]) <= 2e-3

    ts_c = env.reset(seed=12)[1]["task_state"]
    assert not np.allclose(ts_c["hole_xy_nominal_m"], ts_a["hole_xy_nominal_m"])


def test_gymnasium_check_env_and_images() -> None:
    rendering = _rendering_available()
    e = make_env(render_images=rendering, image_size=32, episode_steps=10)
    try:
        check_env(e.unwrapped, skip_render_check=True)
        obs, info = e.reset(seed=3)
        assert obs["agent_pos"].shape == (8,) and obs["wrench"].shape == (6,)
        assert {"hole_xy_m", "depth_m", "tilt_deg", "contact_force_n", "phase"} <= set(info["task_state"])
        if not rendering:
            pytest.skip("no headless GL (EGL/OSMesa) on this machine: images not checked")
        for cam in ("global", "wrist"):
            img = obs["pixels"][cam]
            assert img.shape == (32, 32, 3) and img.dtype == np.uint8 and img.std() > 1.0
    finally:
        e.close()


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_every_variant_builds_and_resets(variant: str) -> None:
    e = make_task_env("insert_peg", (), variant, render_images=False, episode_steps=5)
    try:
        _, info = e.reset(seed=1)
        assert info["task_state"]["depth_m"] < 0  # starts above the hole
        e.step(e.expert_action())
    finally:
        e.close()
    assert make_env(variant="geometry", render_images=False).task_config.peg_radius_m == 0.004


def test_expert_inserts_in_a_redrawn_world_and_pose_replay_jams(env: insert_peg.InsertPegEnv) -> None:
    demo = run_expert(env, SEED, keep_records=True)
    assert demo.success
    phases = [r.phase for r in demo.records]
    assert PHASES.index("insert") in phases and phases[-1] == PHASES.index("hold")
    insert_cmds = [r.command for r in demo.records if r.phase == PHASES.index("insert")]
    for cmd in insert_cmds:  # Σ = TCP frame, S = fx fy fz, Ŵ = push along the peg axis only
        np.testing.assert_array_equal(cmd[COMMAND_SLICES["selection"]], [1, 1, 1, 0, 0, 0])
        assert cmd[COMMAND_SLICES["wrench"]][2] > 5.0 and not np.any(cmd[COMMAND_SLICES["wrench"]][[0, 1]])
    np.testing.assert_array_equal(run_expert(env, SEED).reached_poses, demo.reached_poses)  # deterministic

    expert = run_expert(env, SEED, SEED)
    assert expert.success and expert.failure_category is None
    assert env.task_state()["depth_frac"] >= 0.8

    replay = replay_poses(env, SEED, SEED, demo.reference_poses, demo.gripper)
    assert not replay.success and replay.reached_contact_phase
    assert replay.failure_category in ("excess_force_jam", "insufficient_force")


def test_expert_action_is_one_update_per_step_and_idle_arm_is_a_position_error(
    env: insert_peg.InsertPegEnv,
) -> None:
    env.reset(seed=2)
    a = env.expert_action()
    np.testing.assert_array_equal(a, env.expert_action())
    for _ in range(5):
        env.step(env.hold_action())
    assert not env.is_success() and not env.reached_contact_phase()
    assert env.failure_category() == "position_error" and env.failure_category() in FAILURE_CATEGORIES

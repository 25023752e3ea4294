"""Flip Box: geometry, seeded resets, the gymnasium contract, variants, the expert, replay and images."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from fp2.config import ConfigError
from fp2.control.frames import quat_to_mat, rot6d_to_mat
from fp2_plugins.mujoco.command import COMMAND_SLICES
from fp2_plugins.mujoco.rollouts import replay_poses, run_expert
from fp2_plugins.mujoco.task_env import FAILURE_CATEGORIES
from fp2_plugins.mujoco.tasks import make_task_env, task_variants
from fp2_plugins.mujoco.tasks.flip_box import VARIANTS, FlipBoxConfig, make_env
from fp2_plugins.mujoco.tasks.flip_box_expert import PHASES, FlipGeometry, rot_y, tilt_of


def _rendering_available() -> bool:
    from fp2_plugins.mujoco.cameras import CameraRenderer, RenderingUnavailableError

    env = make_env(render_images=False)
    try:
        CameraRenderer(env.model, height=8, width=8).close()
        return True
    except RenderingUnavailableError:
        return False
    finally:
        env.close()


RENDERING = _rendering_available()
needs_rendering = pytest.mark.skipif(not RENDERING, reason="no headless GL (EGL/OSMesa) on this machine")


@pytest.fixture(scope="module")
def env():
    e = make_env(render_images=False)
    yield e
    e.close()


def test_geometry_arc_normal_and_tipping_angle() -> None:
    g = FlipGeometry(np.zeros(3), 0.11, 0.1, 0.04, 0.005, 0.3, 0.035)
    np.testing.assert_allclose(g.contact_point(0.0), [-0.11, 0.0, 0.03])
    # Upright, the near face is on top: the contact point sits one lever beyond the pivot, a length up.
    np.testing.assert_allclose(g.contact_point(math.pi / 2), [0.03, 0.0, 0.11], atol=1e-12)
    np.testing.assert_allclose(g.push_normal(0.0), [1, 0, 0])
    np.testing.assert_allclose(g.push_normal(math.pi / 2), [0, 0, -1], atol=1e-12)
    assert g.quasi_static_force_n(0.0) == pytest.approx(0.3 * 9.81 * 0.055 / 0.03)
    assert g.quasi_static_force_n(g.tipping_rad) == pytest.approx(0.0, abs=1e-9)
    assert math.degrees(g.tipping_rad) == pytest.approx(math.degrees(math.atan2(0.055, 0.015)))
    assert tilt_of(rot_y(0.3)) == pytest.approx(0.3)


def test_reset_is_seeded_and_perturb_seed_redraws_only_the_unobservable_part(env) -> None:
    obs_a, info_a = env.reset(seed=11)
    geometry, true = env.geometry, env.true_state
    obs_b, _ = env.reset(seed=11)
    np.testing.assert_array_equal(obs_a["agent_pos"], obs_b["agent_pos"])
    np.testing.assert_array_equal(env.geometry.pivot, geometry.pivot)
    np.testing.assert_array_equal(env.true_state["size_m"], true["size_m"])
    env.reset(seed=12)
    assert env.geometry.length_m != geometry.length_m
    obs_p, info_p = env.reset(seed=11, options={"perturb_seed": 5})
    cfg = env.task_config
    # What the cameras see (nominal geometry, start pose) is unchanged; the deviations are re-drawn.
    assert env.geometry.length_m == geometry.length_m and env.geometry.mass_kg == geometry.mass_kg
    np.testing.assert_array_equal(env.geometry.pivot, geometry.pivot)
    np.testing.assert_array_equal(obs_p["agent_pos"], obs_a["agent_pos"])
    assert env.true_state["mass_kg"] != true["mass_kg"]
    assert abs(env.true_state["stop_x_m"] - geometry.pivot[0]) <= cfg.position_dev_m
    size = np.array([geometry.length_m, geometry.width_m, geometry.height_m])
    assert np.all(np.abs(env.true_state["size_m"] - size) <= cfg.size_dev_m)
    assert 0.0 <= env.true_state["gap_m"] <= cfg.gap_max_m
    assert abs(env.true_state["mass_kg"] / geometry.mass_kg - 1) <= cfg.mass_dev_frac + 1e-12
    for name, mu in env.true_state["friction"].items():
        assert abs(mu / getattr(cfg, f"{name}_friction") - 1) <= cfg.friction_dev_frac + 1e-12
    # The model follows the true world: box size and mass, pair friction; the box lies flat at rest.
    np.testing.assert_allclose(env.model.geom_size[env._box_geom], env.true_state["size_m"] / 2)
    assert env.model.body_mass[env._box_body] == pytest.approx(env.true_state["mass_kg"])
    tool_box = env.model.pair_friction[env._pairs["tool_box"], 0]
    assert tool_box == pytest.approx(env.true_state["friction"]["tool_box"])
    assert info_p["task_state"]["tilt_deg"] == pytest.approx(0.0, abs=0.05)
    assert info_a["task_state"]["phase"] == "approach"


def test_same_seed_gives_the_same_trajectory(env) -> None:
    runs = []
    for _ in range(2):
        env.reset(seed=21, options={"perturb_seed": 3})
        runs.append(np.asarray([env.step(env.expert_action())[4]["tcp_pose"] for _ in range(80)]))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_gymnasium_check_env_and_images() -> None:
    e = make_env(render_images=RENDERING, image_size=32, episode_steps=15)
    try:
        check_env(e.unwrapped, skip_render_check=True)
        obs, _ = e.reset(seed=0)
        assert obs["agent_pos"].shape == (8,) and obs["wrench"].shape == (6,)
        if RENDERING:
            for cam in ("global", "wrist"):
                img = obs["pixels"][cam]
                assert img.shape == (32, 32, 3) and img.dtype == np.uint8 and img.std() > 1.0
    finally:
        e.close()


@needs_rendering
def test_texture_variant_changes_the_image() -> None:
    images = []
    for variant in (None, "texture"):
        e = make_env(variant=variant, image_size=48)
        try:
            images.append(e.reset(seed=3)[0]["pixels"]["wrist"].astype(np.float64))
        finally:
            e.close()
    assert np.abs(images[0] - images[1]).mean() > 5.0


def test_every_variant_builds_resets_and_steps() -> None:
    assert set(VARIANTS) >= {"color", "texture", "stiffness", "geometry", "friction"}
    assert task_variants("flip_box") == tuple(sorted(VARIANTS))
    base = FlipBoxConfig()
    for name in VARIANTS:
        e = make_task_env("flip_box", variant=name, render_images=False, episode_steps=5)
        try:
            assert e.task_config != base
            e.reset(seed=1)
            for _ in range(3):
                e.step(e.expert_action())
        finally:
            e.close()
    geo = make_env(variant="geometry", render_images=False)
    geo.reset(seed=1)
    assert geo.geometry.length_m >= 0.13
    geo.close()


def test_bad_configuration_is_rejected_with_the_key_named() -> None:
    with pytest.raises(ValueError, match="variant"):
        make_env(variant="nope")
    with pytest.raises(ConfigError, match="no_such_key"):
        make_env(["no_such_key=1"])
    with pytest.raises(ValueError, match="stop_height_m"):
        make_env(["stop_height_m=0.03"])
    with pytest.raises(RuntimeError, match="reset"):
        make_env(render_images=False).expert_action()


def test_expert_flips_the_box_with_a_turning_force_frame_and_pose_replay_loses_contact(env) -> None:
    seed = 777
    demo = run_expert(env, seed, seed, keep_records=True)
    assert demo.success and env.is_success() and env.failure_category() is None
    assert demo.steps <= env.config.episode_steps
    state = env.task_state()
    assert 80.0 <= state["tilt_deg"] <= 100.0 and state["contact_fraction"] > 0.9
    phases = [r.phase for r in demo.records]
    assert sorted(set(phases)) == list(range(len(PHASES)))
    assert phases == sorted(phases)  # approach → touch → push → ease → retract, in order
    # While pushing, Σ z (base frame) is the contact normal: it turns from +x towards −z with the box.
    pushes = [r for r in demo.records if PHASES[r.phase] == "push"]
    z_axes = []
    for r in (pushes[2], pushes[-2]):
        c = r.command
        assert c[COMMAND_SLICES["selection"]].tolist() == [0, 0, 1, 0, 0, 0]
        assert c[COMMAND_SLICES["wrench"]][2] > 1.0
        tcp_rot = quat_to_mat(r.observation["agent_pos"][3:7].astype(np.float64))  # Σ is relative to it
        z_axes.append(tcp_rot @ rot6d_to_mat(c[COMMAND_SLICES["sigma"]].astype(np.float64))[:, 2])
    assert z_axes[0][0] > 0.95  # early: pushing along +x
    assert z_axes[1][2] < -0.8  # near tipping: pushing mostly down
    assert max(float(np.linalg.norm(f)) for f in demo.forces_tcp) < env.task_config.excess_force_n
    # Replay of the nominal world's commanded (camera-only) reference, in the re-drawn world, with S = 0:
    # an interaction failure.
    nominal = run_expert(env, seed)
    replay = replay_poses(env, seed, seed, nominal.reference_poses, nominal.gripper)
    assert not replay.success and replay.reached_contact_phase
    assert replay.failure_category in FAILURE_CATEGORIES and replay.failure_category != "position_error"

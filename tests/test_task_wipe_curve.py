"""Wipe Curve: geometry, seeded resets, the gymnasium contract, variants, the expert, replay and images."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from fp2.config import ConfigError
from fp2_plugins.mujoco.rollouts import replay_poses, run_expert
from fp2_plugins.mujoco.task_env import FAILURE_CATEGORIES
from fp2_plugins.mujoco.tasks import make_task_env
from fp2_plugins.mujoco.tasks.wipe_curve import VARIANTS, WipeCurveConfig, make_env
from fp2_plugins.mujoco.tasks.wipe_curve_expert import PHASES, ArcSurface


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


def test_arc_surface_projection_inverts_points_and_the_tool_faces_the_normal() -> None:
    surf = ArcSurface((0.5, 0.02, 0.1), 1.5, 0.25)
    for s, a, h in ((-0.1, 0.01, 0.003), (0.0, 0.0, 0.0), (0.12, -0.02, -0.001)):
        np.testing.assert_allclose(surf.project(surf.point(s, a, h)), (s, a, h), atol=1e-12)
        rot = surf.tcp_rot(s)
        np.testing.assert_allclose(rot[:, 2], -surf.normal(s), atol=1e-12)  # TCP z pushes into the surface
        ds = 1e-6  # TCP x is the wiping tangent (direction of increasing s)
        tangent = (surf.point(s + ds) - surf.point(s - ds)) / (2 * ds)
        np.testing.assert_allclose(rot[:, 0], tangent / np.linalg.norm(tangent), atol=1e-6)
    np.testing.assert_allclose(surf.point(0.0)[2], 0.35)  # the top is radius above the axis


def test_reset_is_seeded_and_perturb_seed_redraws_only_the_unobservable_part(env) -> None:
    obs_a, info_a = env.reset(seed=11)
    nominal, true, friction = env.nominal, env.surface, env.friction
    obs_b, _ = env.reset(seed=11)
    np.testing.assert_array_equal(obs_a["agent_pos"], obs_b["agent_pos"])
    assert env.surface == true and env.friction == friction
    env.reset(seed=12)
    assert env.nominal != nominal
    obs_p, _ = env.reset(seed=11, options={"perturb_seed": 5})
    cfg = env.task_config
    assert env.nominal == nominal  # what the cameras see is unchanged, start pose included
    np.testing.assert_array_equal(obs_p["agent_pos"], obs_a["agent_pos"])
    assert env.surface != true and env.friction != friction
    dev = env.task_state()["height_deviation_m"]
    assert abs(dev) <= cfg.height_dev_m and dev != info_a["task_state"]["height_deviation_m"]
    assert abs(env.surface.radius_m / nominal.radius_m - 1) <= cfg.radius_dev_frac + 1e-12
    assert abs(env.friction / cfg.friction - 1) <= cfg.friction_dev_frac + 1e-12
    # The model follows the true surface: the cylinder's radius and the pair's friction.
    assert env.model.geom_size[env._surface_geom, 0] == pytest.approx(env.surface.radius_m)
    assert env.model.pair_friction[0, 0] == pytest.approx(env.friction)


def test_same_seed_gives_the_same_trajectory(env) -> None:
    runs = []
    for _ in range(2):
        env.reset(seed=21, options={"perturb_seed": 3})
        poses = [env.step(env.expert_action())[4]["tcp_pose"] for _ in range(30)]
        runs.append(np.asarray(poses))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_check_env_passes() -> None:
    e = make_env(render_images=RENDERING, image_size=32, episode_steps=15)
    try:
        check_env(e.unwrapped, skip_render_check=True)
    finally:
        e.close()


def test_expert_wipes_every_region_in_a_redrawn_world_with_the_force_in_band(env) -> None:
    ep = run_expert(env, 777, 777, keep_records=True)
    assert ep.success and ep.score == 1.0 and ep.failure_category is None
    state = env.task_state()
    assert state["regions_wiped"].all() and state["reached_contact"] and env.reached_contact_phase()
    lo, hi = env.task_config.force_band_n
    assert lo <= state["max_force_n"] <= hi  # never left the band while over the path
    phases = np.array([r.phase for r in ep.records])
    wipe = phases == PHASES.index("wipe")
    assert wipe.sum() > 100 and np.all(np.diff(phases) >= 0)
    # Ground-truth labels: position mode while approaching, fz force mode with the wiping force on contact.
    cmds = np.array([r.command for r in ep.records])
    np.testing.assert_array_equal(cmds[phases == 0, 14:20], 0.0)
    np.testing.assert_array_equal(cmds[wipe, 14:20], np.tile([0, 0, 1, 0, 0, 0], (wipe.sum(), 1)))
    np.testing.assert_allclose(cmds[wipe, 22], env.task_config.expert.force_n)
    fz = ep.forces_tcp[wipe, 2]
    assert abs(fz.mean() - env.task_config.expert.force_n) < 0.5 and fz.std() < 0.5
    # Wiped strips turned clean; a reset makes them dirty again.
    n = len(env._strips)
    np.testing.assert_allclose(env.model.geom_rgba[env._strips], np.tile(env.task_config.clean_rgba, (n, 1)))
    env.reset(seed=777)
    np.testing.assert_allclose(env.model.geom_rgba[env._strips], np.tile(env.task_config.dirt_rgba, (n, 1)))
    assert env.score() == 0.0


def test_pose_replay_fails_for_interaction_reasons(env) -> None:
    demo = run_expert(env, 779)
    assert demo.success
    replay = replay_poses(env, 779, 779, demo.reference_poses, demo.gripper)
    assert not replay.success and replay.score < 0.5
    assert replay.reached_contact_phase
    assert replay.failure_category in FAILURE_CATEGORIES[1:]  # not a position error


def test_holding_still_is_a_position_error(env) -> None:
    env.reset(seed=5)
    for _ in range(10):
        env.step(env.hold_action())
    assert env.score() == 0.0 and not env.reached_contact_phase()
    assert env.failure_category() == "position_error"


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_variants_build_and_reset(variant: str) -> None:
    e = make_task_env("wipe_curve", (), variant, render_images=False, episode_steps=5)
    try:
        _, info = e.reset(seed=1)
        assert info["task_state"]["completion"] == 0.0
        e.step(e.expert_action())
    finally:
        e.close()
    assert {"color", "texture", "stiffness", "geometry", "friction"} <= set(VARIANTS)


def test_bad_config_is_rejected() -> None:
    with pytest.raises(ConfigError, match="no_such_key"):
        make_env(["no_such_key=1"], render_images=False)
    with pytest.raises(ValueError, match="variant"):
        make_env(variant="plaid", render_images=False)
    with pytest.raises(ValueError, match="radius_range_m"):
        WipeCurveConfig(radius_range_m=(0.3, 0.2))
    with pytest.raises(ValueError, match="50 deg"):
        WipeCurveConfig(radius_range_m=(0.1, 0.2))


@needs_rendering
def test_images_render_and_show_the_regions() -> None:
    e = make_env(image_size=48)
    try:
        obs, _ = e.reset(seed=2)
        for cam in ("global", "wrist"):
            img = obs["pixels"][cam]
            assert img.shape == (48, 48, 3) and img.dtype == np.uint8 and img.std() > 1.0
        before = obs["pixels"]["global"].astype(int)
        e.model.geom_rgba[e._strips] = (0.0, 1.0, 0.0, 1.0)  # all wiped: the global view changes
        after = e.step(e.hold_action())[0]["pixels"]["global"]
        assert np.abs(after.astype(int) - before).sum() > 0
    finally:
        e.close()


def test_stopping_halfway_with_the_right_force_is_a_position_error(env) -> None:
    """An incomplete wipe whose force stayed in the band is the motion's fault, not the interaction's."""
    env.reset(seed=780, options={"perturb_seed": 780})
    while env.task_state()["completion"] < 0.5:
        env.step(env.expert_action())
    hold = env.expert_action()
    hold[:7] = env.arm.tcp_pose()  # stop here, still pressing with the expert's force
    for _ in range(40):
        env.step(hold)
    assert 0.0 < env.score() < 1.0 and abs(env.task_state()["contact_force_n"] - 10.0) < 1.0
    assert env.failure_category() == "position_error"

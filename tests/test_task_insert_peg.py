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
    # Every hidden offset lies inside the chamfer's capture (a compliant peg is centred), a reference
    # further off than the capture rests on the flat rim.
    assert cfg.hole_offset_range_m[1] < hole.mouth_radius_m - cfg.peg_radius_m < 0.002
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
    lo, hi = env.task_config.hole_offset_range_m
    assert lo - 1e-9 <= offset <= hi + 1e-9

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


def _rim_wrench(cop_xy_m: tuple[float, float], fz_n: float) -> np.ndarray:
    """Robot-on-environment wrench about the TCP of a push (0, 0, −F) carried at ``cop_xy_m`` (base frame)."""
    f = np.array([0.0, 0.0, -fz_n])
    return np.r_[f, np.cross([*cop_xy_m, 0.0], f)]


def _regulate(regulator: object, pose: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """One regulator step on ``wrench``: its push (base x, base y, along the peg axis), N; S = fx fy fz."""
    from fp2_plugins.mujoco.regulation import Measurement

    reg = regulator.act(Measurement(2.0, pose, np.zeros(6), wrench, wrench, 1.0), pose)  # type: ignore[attr-defined]
    if not wrench.any():
        return np.zeros(3)
    np.testing.assert_array_equal(reg.selection, [1, 1, 1, 0, 0, 0])
    return np.array([reg.wrench[0], -reg.wrench[1], reg.wrench[2]])  # TCP x = base x, TCP y = −base y


def _on_the_top_face(search: str) -> tuple[object, np.ndarray, object]:
    # The earlier geometry (1–2 mm offsets beyond a 0.8 mm chamfer), where almost every episode searches.
    e = make_env(
        [f"expert.search={search}", "hole_offset_range_m=[0.001,0.002]", "chamfer_m=0.0008"],
        render_images=False,
    )
    try:
        e.reset(seed=SEED)
        world, cfg, regulator = e.visible_world(), e.task_config.expert, e.make_regulator()
    finally:
        e.close()
    pose = np.r_[world.hole_xy_m, world.top_z_m + 1e-4, 0.0, 1.0, 0.0, 0.0]
    _regulate(regulator, pose, np.zeros(6))  # past the plan's descent start: the contact phases come next
    return regulator, pose, cfg


def test_linear_rim_search_is_a_linear_law_of_the_torque_pushing_away_from_the_support() -> None:
    """A peg carried off-axis (the rim holds it on the side away from the hole) is pushed the other way, in
    proportion to the torque, bounded; a centred support gives a pure axial push; the sign reverses with r."""
    from fp2_plugins.mujoco.tasks.insert_peg_expert import PegExpertConfig

    assert PegExpertConfig().search == "bounded"  # the default; see the module docstring
    with pytest.raises(ValueError, match="search"):
        PegExpertConfig(search="spiral")
    regulator, pose, cfg = _on_the_top_face("linear")
    gain, press = cfg.torque_gain_n_per_nm, cfg.press_n
    push = _regulate(regulator, pose, _rim_wrench((0.0005, 0.0), 4.0))  # τ = 2 mN m: 0.66 N sideways
    np.testing.assert_allclose(push, [-gain * 0.0005 * 4.0, 0.0, press], atol=1e-9)
    push = _regulate(regulator, pose, _rim_wrench((-0.003, 0.003), 4.0))  # big torque: bounded push
    np.testing.assert_allclose(push[:2], cfg.lateral_max_n * np.array([1.0, -1.0]) / np.sqrt(2.0), atol=1e-9)
    assert regulator.phase_name == "search"  # type: ignore[attr-defined]
    push = _regulate(regulator, pose, _rim_wrench((0.0, 0.0), 4.0))
    np.testing.assert_allclose(push, [0.0, 0.0, press], atol=1e-9)


def test_reactive_rim_search_pushes_away_from_the_support_and_reverses_across_the_hole() -> None:
    """The reactive law: a centre of pressure r = (τy, −τx) / f_z off the axis means a light press and a
    sideways push the other way; when r flips, so does the push; a centred support means push along z."""
    regulator, pose, cfg = _on_the_top_face("reactive")
    push = _regulate(regulator, pose, _rim_wrench((0.003, 0.0), 10.0))
    np.testing.assert_allclose(push, [-cfg.slide_force_n, 0.0, cfg.slide_press_n], atol=1e-9)
    assert regulator.phase_name == "search"  # type: ignore[attr-defined]
    push = _regulate(regulator, pose, _rim_wrench((-0.002, -0.002), 10.0))  # crossed the hole
    np.testing.assert_allclose(push[:2], cfg.slide_force_n * np.array([1.0, 1.0]) / np.sqrt(2.0), atol=1e-9)
    push = _regulate(regulator, pose, _rim_wrench((0.0005, 0.0), 10.0))  # centred: push in
    np.testing.assert_allclose(push, [0.0, 0.0, cfg.insert_force_n], atol=1e-9)
    assert regulator.phase_name == "insert"  # type: ignore[attr-defined]


@pytest.mark.parametrize("search", ["bounded", "linear", "reactive"])
def test_every_rim_search_inserts_over_seeds(search: str) -> None:
    # The earlier geometry (1–2 mm offsets beyond a 0.8 mm chamfer), where almost every episode searches.
    e = make_env(
        [f"expert.search={search}", "hole_offset_range_m=[0.001,0.002]", "chamfer_m=0.0008"],
        render_images=False,
    )
    try:
        wins = sum(run_expert(e, seed).success for seed in range(400, 412))
    finally:
        e.close()
    # Seeds 100-199 on the dev CPU: bounded 100, reactive 99, linear 96 of 100.
    assert wins >= 9

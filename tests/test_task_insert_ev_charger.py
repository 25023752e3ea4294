"""Insert EV Charger: scene, seeded resets, unobservable re-draws, variants, expert, replay, images."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from fp2.config import ConfigError
from fp2.control.frames import quat_to_mat
from fp2_plugins.mujoco.arm import build_model, pad_tool
from fp2_plugins.mujoco.cameras import RenderingUnavailableError
from fp2_plugins.mujoco.command import COMMAND_SLICES, unpack_command
from fp2_plugins.mujoco.rollouts import replay_poses, run_expert
from fp2_plugins.mujoco.task_env import FAILURE_CATEGORIES
from fp2_plugins.mujoco.tasks import make_task_env
from fp2_plugins.mujoco.tasks.insert_ev_charger import (
    INSTRUCTION,
    PHASES,
    VARIANTS,
    InsertEVChargerConfig,
    InsertEVChargerEnv,
    make_env,
)

SEED = 777


def _rendering_available() -> bool:
    try:
        from fp2_plugins.mujoco.cameras import CameraRenderer

        CameraRenderer(build_model(pad_tool()), height=8, width=8).close()
        return True
    except RenderingUnavailableError:
        return False


RENDERING = _rendering_available()
needs_rendering = pytest.mark.skipif(not RENDERING, reason="no headless GL (EGL/OSMesa) on this machine")


@pytest.fixture(scope="module")
def env() -> InsertEVChargerEnv:
    e = make_env(render_images=False)
    yield e
    e.close()


def _start(env: InsertEVChargerEnv, seed: int, perturb: int | None = None) -> dict:
    obs, info = env.reset(seed=seed, options=None if perturb is None else {"perturb_seed": perturb})
    return {"agent_pos": obs["agent_pos"].copy(), **info["task_state"]}


def test_reset_is_seeded_and_deterministic(env: InsertEVChargerEnv) -> None:
    def rollout() -> tuple[np.ndarray, np.ndarray]:
        first = _start(env, SEED)["agent_pos"]
        for _ in range(30):
            obs, *_ = env.step(env.expert_action())
        return first, np.concatenate([obs["agent_pos"], obs["wrench"]])

    a0, a1 = rollout()
    b0, b1 = rollout()
    np.testing.assert_array_equal(a0, b0)
    np.testing.assert_array_equal(a1, b1)
    other = _start(env, SEED + 1)
    assert not np.allclose(other["socket_pos_nominal"], _start(env, SEED)["socket_pos_nominal"])


def test_perturb_seed_redraws_only_the_unobservable_part(env: InsertEVChargerEnv) -> None:
    c = env.task_config
    nominal, redrawn = _start(env, SEED), _start(env, SEED, perturb=5)
    rot = nominal["socket_pose"][3:]
    np.testing.assert_array_equal(nominal["socket_pos_nominal"], redrawn["socket_pos_nominal"])
    np.testing.assert_array_equal(rot, redrawn["socket_pose"][3:])  # orientation is visible
    np.testing.assert_array_equal(nominal["agent_pos"], redrawn["agent_pos"])  # same start pose
    offset = env.socket_rot.T @ (redrawn["socket_pose"][:3] - redrawn["socket_pos_nominal"])
    assert np.abs(offset[:2]).max() <= c.socket_lateral_jitter_m + 1e-12
    assert abs(offset[2]) <= c.socket_depth_jitter_m + 1e-12
    assert not np.allclose(nominal["socket_pose"][:3], redrawn["socket_pose"][:3])
    assert nominal["detent_force_n"] != redrawn["detent_force_n"]
    lo, hi = c.detent_force_range_n
    for s in (nominal, redrawn):
        assert lo * (1 - c.detent_force_jitter) <= s["detent_force_n"] <= hi * (1 + c.detent_force_jitter)
        assert s["detent_force_n"] < env.arm.config.law.max_wrench[2]  # the law can out-push any detent
    assert _start(env, SEED, perturb=5)["detent_force_n"] == redrawn["detent_force_n"]


def test_check_env_and_images() -> None:
    e = make_env(render_images=RENDERING, image_size=32, episode_steps=10)
    try:
        check_env(e.unwrapped, skip_render_check=True)
        obs, _ = e.reset(seed=SEED)
        assert obs["agent_pos"].shape == (8,) and obs["wrench"].shape == (6,)
        if RENDERING:
            for cam in ("global", "wrist"):
                img = obs["pixels"][cam]
                assert img.shape == (32, 32, 3) and img.dtype == np.uint8 and img.std() > 1.0
    finally:
        e.close()


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_variants_build_and_reset(variant: str) -> None:
    e = make_task_env("insert_ev_charger", (), variant, render_images=False, episode_steps=5)
    try:
        assert e.task_config != InsertEVChargerConfig()
        e.reset(seed=SEED)
        _, _, terminated, _, info = e.step(e.expert_action())
        assert not terminated and not info["sim_unstable"]
    finally:
        e.close()
    assert {"color", "texture", "stiffness", "geometry", "friction"} <= set(VARIANTS)


def test_bad_variant_and_override_are_clear_errors() -> None:
    with pytest.raises(ValueError, match="variant 'nope'"):
        make_env(variant="nope", render_images=False)
    with pytest.raises(ConfigError, match="detent"):
        make_env(["detent_force=3"], render_images=False)
    with pytest.raises(ValueError, match="bore_depth_m"):
        make_env(["bore_depth_m=0.02"], render_images=False)


def test_expert_seats_the_plug_with_force_along_the_socket_axis(env: InsertEVChargerEnv) -> None:
    episode = run_expert(env, SEED, SEED, keep_records=True)
    assert episode.success and episode.failure_category is None
    assert INSTRUCTION and PHASES == ("approach", "enter", "push", "hold")
    phases = [r.phase for r in episode.records]
    assert phases[0] == 0 and phases[-1] == 3 and np.all(np.diff(phases) >= 0)
    state = env.task_state()
    assert state["latched"] and state["seated"]
    axis = env.socket_rot[:, 2]
    max_wrench = np.asarray(env.arm.config.law.max_wrench)
    for rec in episode.records:
        cmd, _ = unpack_command(rec.command)
        if rec.phase < 2:
            np.testing.assert_array_equal(cmd.selection, np.zeros(6))  # approach in position mode
            continue
        np.testing.assert_array_equal(cmd.selection, [1, 1, 1, 0, 0, 0])
        r_tcp = quat_to_mat(rec.observation["agent_pos"][3:7].astype(np.float64))
        np.testing.assert_allclose(r_tcp @ cmd.sigma_rel[:, 2], axis, atol=0.02)  # Σ z = socket axis
        assert 0 < cmd.wrench_des[2] <= max_wrench[2] and np.all(cmd.wrench_des[3:] == 0)
        assert np.linalg.norm(cmd.wrench_des[:2]) <= env.task_config.expert_wiggle_force_n + 1e-5
    pushes = [r.command[COMMAND_SLICES["wrench"]][2] for r in episode.records if r.phase == 2]
    assert max(pushes) > state["detent_force_n"]  # the ramp went past the detent


def test_pose_replay_stalls_for_lack_of_force(env: InsertEVChargerEnv) -> None:
    demo = run_expert(env, SEED)
    assert demo.success
    replay = replay_poses(env, SEED, SEED, demo.reference_poses, demo.gripper)
    assert not replay.success
    assert replay.reached_contact_phase and replay.failure_category == "insufficient_force"
    state = env.task_state()
    assert not state["latched"] and state["max_axial_force_n"] < state["detent_force_n"]


def test_holding_still_is_a_position_error(env: InsertEVChargerEnv) -> None:
    env.reset(seed=SEED)
    for _ in range(3):
        env.step(env.hold_action())
    assert not env.reached_contact_phase()
    assert env.failure_category() == "position_error" and "position_error" in FAILURE_CATEGORIES


def test_expert_unjams_a_plug_wedged_on_the_chamfer() -> None:
    """With high friction (μ ≈ 0.97 here) a straight push wedges the plug in a chamfer corner; the expert
    feels no progress at full force, eases off and circles it laterally (Ŵ gets x/y parts) until it drops
    in. Seed 108 of the friction variant is such a world (re-pick it if the task's draws change)."""
    e = make_env(variant="friction", render_images=False)
    try:
        episode = run_expert(e, 108, keep_records=True)
        lateral = [np.linalg.norm(r.command[COMMAND_SLICES["wrench"]][:2]) for r in episode.records]
        assert max(lateral) > 0.5 * e.task_config.expert_wiggle_force_n, "no wedge in this world: re-pick"
        assert episode.success
    finally:
        e.close()

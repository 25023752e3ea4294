"""The multi-rate runtime: exact stage rates, determinism, chunk switching, modes, faults, real-time loop.

The task is a PressTable-like demo (press a table with the pusher tool). The RFM is the tiny toy backend
whose delta normaliser is set so that every chunk descends 1 cm from the observed pose (a "quickly fit"
RFM: the network's random output is scaled to ~0), ψ is random, and π_F is a ForcePolicy whose head is
fixed to push: z force-controlled at ``PUSH_N``. These tests are about the runtime, not learning.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import pytest
import torch

from fp2.bench.timing import single_thread
from fp2.compressor import CompressorConfig, ContextCompressor
from fp2.config import ConfigError
from fp2.control.law import HybridLawConfig
from fp2.control.safety import SafeCommand, SafetyConfig
from fp2.force_policy import ForcePolicy, make_force_policy_config
from fp2.robots.interface import Robot, RobotCommand
from fp2.robots.sim import TaskEnvRobot
from fp2.runtime import (
    STEP_FIELDS,
    EpisodeLog,
    FaultConfig,
    PeriodicScheduler,
    PolicyStack,
    ReferenceGenerator,
    RuntimeConfig,
    apply_safe_command,
    run_episode,
)
from fp2_adapters.toy.backend import ToyBackend
from fp2_plugins.mujoco.arm import SceneConfig, pusher_tool, sliding_contact_xml, table_xml
from fp2_plugins.mujoco.sim_robot import SimArmConfig
from fp2_plugins.mujoco.task_env import SceneSpec, TaskEnv, TaskEnvConfig

TABLE_Z = 0.30
DOWN = np.array([0.0, 1.0, 0.0, 0.0])
PUSH_N = 8.0
FORCE_LIMIT_N = 20.0  # the law's measured-force limit and the watchdog's hard limit
Z_DIM, HIST = 16, 25


class PressTable(TaskEnv):
    """Press the table at a randomised spot (copied pattern from tests/test_sim_robot.py)."""

    def scene(self) -> SceneSpec:
        contact = sliding_contact_xml("tool_tip", "table", body1="tool_mount", body2="table")
        return SceneSpec(
            tool=pusher_tool(), worldbody=table_xml(TABLE_Z), contact=contact, scene=SceneConfig()
        )

    def reset_task(self, rng: np.random.Generator) -> np.ndarray:
        self.spot = np.array([rng.uniform(0.4, 0.55), rng.uniform(-0.1, 0.1)])
        return np.array([*self.spot, TABLE_Z + 0.02, *DOWN])

    def is_success(self) -> bool:
        return bool(abs(self.arm.wrench_tcp()[2] - PUSH_N) < 0.5)

    def expert_action(self) -> np.ndarray:
        return self.hold_action()


class SimRobot(TaskEnvRobot):
    """The sim robot with constant camera images (no GL needed) that records the *true* force after every
    step and counts the law's 1 kHz ticks by wrapping ``SimArm.tick``."""

    def __init__(self, env: TaskEnv) -> None:
        super().__init__(env)
        self.true_force_n: list[float] = []
        self.law_ticks = 0
        self.image_reads = 0
        arm, tick = env.arm, env.arm.tick

        def counted_tick(command: Any) -> None:
            self.law_ticks += 1
            tick(command)

        arm.tick = counted_tick  # step_control calls self.tick: the instance attribute wins

    def read_images(self, cameras: Sequence[str]) -> dict[str, np.ndarray]:
        self.image_reads += 1
        return {cam: np.full((16, 16, 3), 90 + 40 * i, dtype=np.uint8) for i, cam in enumerate(cameras)}

    def send(self, command: RobotCommand) -> None:
        super().send(command)
        self.true_force_n.append(float(np.linalg.norm(self.env.arm.wrench_base()[:3])))


def make_env(force_limit_n: float = 80.0) -> PressTable:
    arm = SimArmConfig(law=HybridLawConfig(measured_force_limit_n=force_limit_n))
    return PressTable(TaskEnvConfig(render_images=False, episode_steps=100_000, arm=arm))


def make_stack(
    variant: str = "fp2", *, with_policy: bool = True, move_m: float = -0.01, axis: int = 2
) -> PolicyStack:
    """Chunks of 16 waypoints at 15 Hz (1.07 s, longer than the 0.5 s RFM period, as in the paper) that
    start at the observed pose and move ``move_m`` along base ``axis``."""
    backend = ToyBackend.create(tiny=True, seed=0, chunk_length=16)
    h = backend.chunk_length
    delta_mean = torch.zeros(h, 6)
    delta_mean[:, axis] = move_m * torch.arange(h) / (h - 1)
    backend.set_normalization(delta_mean=delta_mean, delta_std=torch.full((h, 6), 1e-4))
    if not with_policy:
        return PolicyStack(backend, instruction="press the table")
    torch.manual_seed(0)
    psi = ContextCompressor(
        CompressorConfig(token_dim=backend.token_dim, latent_dim=Z_DIM, num_heads=2, num_blocks=1)
    )
    policy = ForcePolicy(
        make_force_policy_config(variant, z_dim=Z_DIM, history_steps=HIST, hidden_sizes=(32,))
    )
    with torch.no_grad():  # a π_F stand-in: Σ = TCP frame, S = z only, Ŵ_z = PUSH_N (robot-on-environment)
        policy.head.weight.zero_()
        policy.head.bias[6:12] = torch.tensor([-6.0, -6.0, 6.0, -6.0, -6.0, -6.0])
        policy.head.bias[12:18] = torch.tensor(
            [0.0, 0.0, PUSH_N / policy.config.force_scale_n, 0.0, 0.0, 0.0]
        )
        if policy.regen_head is not None:
            last = policy.regen_head.velocity[-1]  # a constant velocity: K Euler steps from 0 land on it
            last.weight.zero_()
            raw = torch.zeros(policy.config.regen_horizon, 8)
            raw[:, 0] = 0.1  # +5 mm along x from the current pose (regen_position_scale_m = 0.05)
            raw[:, 3:7] = torch.tensor(DOWN)
            last.bias.copy_(raw.flatten())
    return PolicyStack(backend, psi, policy, instruction="press the table")


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """Batch-1 CPU inference on a shared 2-core machine: OpenMP threads only add contention."""
    with single_thread():
        yield


def safety_config() -> SafetyConfig:
    lim = FORCE_LIMIT_N
    return SafetyConfig(
        max_wrench=(15.0, 15.0, 15.0, 2.0, 2.0, 2.0),
        max_force_norm_n=15.0,
        watchdog_soft_force_n=0.9 * lim,
        watchdog_hard_force_n=lim,
    )


def _physical(log: EpisodeLog) -> dict[str, np.ndarray]:
    return {k: v for k, v in log.steps.items() if not k.endswith("_ms")}


# ----------------------------------------------------------------------------- rates and determinism
def test_sim_time_runs_every_stage_exactly_at_its_rate() -> None:
    robot = SimRobot(make_env())
    stack = make_stack()
    infer_calls = stack.backend.num_forward_calls
    predict_calls = []
    predict = stack.force_policy.predict
    stack.force_policy.predict = lambda inputs: predict_calls.append(1) or predict(inputs)  # type: ignore[method-assign]
    duration = 2.0
    log = run_episode(robot, stack, RuntimeConfig(rfm_latency_s=0.1), duration_s=duration, seed=3)
    assert len(log) == duration * 50 == robot.steps
    assert stack.backend.num_forward_calls - infer_calls == duration * 2  # RFM at 2 Hz
    assert len(predict_calls) == duration * 50  # π_F at 50 Hz
    assert robot.law_ticks == duration * 1000  # the law at 1 kHz
    assert log.counts == {"steps": 100, "rfm_calls": 4, "policy_calls": 100, "law_ticks": 2000}
    issued = np.flatnonzero(log.steps["rfm_call_issued"] >= 0).tolist()
    assert issued == [0, 25, 50, 75]
    # The primed first call is adopted at once; later ones 0.1 s (5 steps) after their observation.
    assert [c["adopted_step"] for c in log.rfm_calls] == [0, 30, 55, 80]
    assert [c["latency_s"] for c in log.rfm_calls] == pytest.approx([0.0, 0.1, 0.1, 0.1])
    chunk_call = log.steps["chunk_call"]
    assert chunk_call[29] == 0 and chunk_call[30] == 1 and chunk_call[-1] == 3
    assert robot.image_reads == 4
    assert np.all(np.isfinite(log.steps["pi_ms"])) and np.isfinite(log.steps["rfm_ms"][30])


def test_same_seed_gives_the_identical_episode() -> None:
    logs = [run_episode(SimRobot(make_env()), make_stack(), duration_s=1.0, seed=s) for s in (5, 5, 6)]
    a, b, c = (_physical(log) for log in logs)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert logs[0].events == logs[1].events
    assert not np.array_equal(a["measured_pose"], c["measured_pose"])


def test_no_stall_and_no_jump_at_chunk_boundaries() -> None:
    """Each chunk moves 3 cm along x in free space; the next one arrives while the arm still moves. The
    reference neither jumps nor stops at a switch: the spline starts from the commanded motion state."""
    cfg = RuntimeConfig(mode="foundation_only", rfm_latency_s=0.1)
    stack = make_stack(with_policy=False, move_m=0.03, axis=0)
    log = run_episode(SimRobot(make_env()), stack, cfg, duration_s=1.2, seed=0)
    assert [c["adopted_step"] for c in log.rfm_calls[1:]] == [30, 55]
    x = log.steps["reference_pose"][:, 0]
    step_m = np.diff(x)  # reference advance per 20 ms
    for k in (30, 55):
        before = step_m[k - 11 : k - 1].mean()
        after = step_m[k - 1 : k + 9].mean()
        assert before > 0.0004  # ~30 mm/s
        assert after == pytest.approx(before, rel=0.4)  # no stall across the switch
        assert abs(step_m[k - 1]) < 2 * before  # no position jump at the switch


# ----------------------------------------------------------------------------- modes
def test_fp2_mode_presses_with_the_policy_force() -> None:
    log = run_episode(SimRobot(make_env()), make_stack(), RuntimeConfig(), duration_s=3.0, seed=1)
    assert log.steps["safe_selection"][-1].tolist() == [0, 0, 1, 0, 0, 0]
    assert log.steps["measured_wrench_tcp"][-1, 2] == pytest.approx(PUSH_N, abs=0.3)
    assert set(log.steps["policy_status"]) == {"ok"}
    assert log.meta["robot"]["success"] is True


def test_foundation_only_is_pure_impedance_without_psi_and_policy() -> None:
    stack = make_stack(with_policy=False)
    log = run_episode(
        SimRobot(make_env()), stack, RuntimeConfig(mode="foundation_only"), duration_s=1.0, seed=1
    )
    assert not log.steps["safe_selection"].any() and not log.steps["safe_wrench"].any()
    assert set(log.steps["policy_status"]) == {"off"}
    assert log.counts["policy_calls"] == 0
    with pytest.raises(ConfigError, match="force policy"):
        run_episode(SimRobot(make_env()), stack, RuntimeConfig(mode="fp2"), duration_s=0.1)


def test_regen_mode_replaces_the_rfm_reference_with_a_F() -> None:
    stack = make_stack("fp2+regen")
    log = run_episode(SimRobot(make_env()), stack, RuntimeConfig(mode="regen"), duration_s=0.6, seed=2)
    expected = log.steps["measured_pose"][:, :3] + np.array([0.005, 0.0, 0.0])
    np.testing.assert_allclose(log.steps["trajectory_pose"][:, :3], expected, atol=1e-6)
    with pytest.raises(ConfigError, match="regen"):
        run_episode(SimRobot(make_env()), make_stack("fp2"), RuntimeConfig(mode="regen"), duration_s=0.1)


def test_stack_checks_name_what_does_not_fit() -> None:
    stack = make_stack()
    with pytest.raises(ConfigError, match="history_steps"):
        stack.check_mode("fp2", HIST + 1)
    no_psi = PolicyStack(stack.backend, None, stack.force_policy)
    with pytest.raises(ConfigError, match="compressor"):
        no_psi.check_mode("fp2", HIST)
    with pytest.raises(ConfigError, match="positive integer"):
        RuntimeConfig(rfm_hz=3.0)
    with pytest.raises(ConfigError, match="control_hz"):
        RuntimeConfig(control_hz=990.0)
    assert (
        RuntimeConfig().latency_for("toy") == 0.1
        and RuntimeConfig(rfm_latency_s=0.3).latency_for("toy") == 0.3
    )


# ----------------------------------------------------------------------------- faults
def test_faults_never_crash_and_never_exceed_the_force_limit() -> None:
    """Contact starts near step 50; then every fault hits while the tool presses the table."""
    faults = FaultConfig(
        nan_wrench=((70, 80), (150, 153)),
        dropout=((90, 100),),
        rfm_latency_spikes=((3, 2.0),),  # call 3 (observed at step 100) arrives 2 s late
        policy_exception=((110, 125),),
        wrench_overdrive=((220, 280),),
    )
    robot = SimRobot(make_env(force_limit_n=FORCE_LIMIT_N))
    cfg = RuntimeConfig(safety=safety_config())
    log = run_episode(robot, make_stack(move_m=-0.02), cfg, duration_s=6.0, seed=4, faults=faults)
    assert len(log) == 300 and log.counts["law_ticks"] == 6000  # ran to the end
    force = np.array(robot.true_force_n)
    assert force[60:70].min() > 0.5 * PUSH_N  # pressing before the faults start
    assert force.max() <= 1.1 * FORCE_LIMIT_N
    assert force[240:280].min() > 14.0  # overdrive: the clamped 15 N are applied, not 150 N
    kinds = {e["kind"] for e in log.events}
    assert {
        "bad_sensor",
        "policy_error",
        "stale_context",
        "wrench_clamped",
        "fault_wrench_overdrive",
    } <= kinds
    faults_seen = log.steps["sample_fault"]
    assert (faults_seen[90:100] == "dropout").all() and (faults_seen[70:80] == "nan_wrench").all()
    assert set(log.steps["safety_mode"][90:100]) == {"bad_sensor"}
    assert set(log.steps["policy_status"][110:125]) == {"error"}
    assert not log.steps["safe_selection"][111:125].any()  # π_F failing → S = 0
    assert [e["step"] for e in log.events_of("rfm_skipped")] == [75]  # no RFM call on a NaN observation
    late = log.rfm_calls[3]
    assert (
        late["obs_step"] == 100
        and late["adopted_step"] == 100 + 105
        and late["latency_s"] == pytest.approx(2.1)
    )
    assert [e["step"] for e in log.events_of("rfm_busy")] == [125, 150, 175, 200]
    assert "stale" in set(log.steps["safety_mode"][180:205])
    # Overdrive: π_F asked for 10× the limit (150 N); the robot got at most the 15 N clamp.
    np.testing.assert_allclose(log.steps["policy_wrench"][220:280, 2], 150.0)
    assert np.linalg.norm(log.steps["safe_wrench"][:, :3], axis=1).max() <= 15.0 + 1e-9
    assert np.all(np.isfinite(log.steps["reference_pose"]))


def test_rfm_exception_keeps_the_old_chunk() -> None:
    faults = FaultConfig(rfm_exceptions=(1,))
    log = run_episode(SimRobot(make_env()), make_stack(), duration_s=1.2, seed=0, faults=faults)
    assert log.rfm_calls[1]["status"] == "failed" and "injected" in log.rfm_calls[1]["error"]
    assert log.steps["chunk_call"][30:55].tolist() == [0] * 25 and log.steps["chunk_call"][-1] == 2


# ----------------------------------------------------------------------------- reference + safety
def test_reference_hold_pauses_and_resumes_without_a_jump() -> None:
    """While held the reference repeats; released, it continues exactly where the trajectory paused."""
    start = np.array([0.5, 0.0, 0.3, *DOWN])
    chunk = np.tile(np.array([0.5, 0.0, 0.3, *DOWN, 1.0]), (8, 1))
    chunk[:, 0] += 0.01 * np.arange(8)
    gens = [ReferenceGenerator(RuntimeConfig()) for _ in range(2)]
    for gen in gens:
        gen.reset(start, 1.0)
        gen.adopt(chunk, 1 / 15, np.tile(start, (10, 1)), 0.0)
    free = [gens[0].next(hold=False).pose for _ in range(8)]
    paused = [gens[1].next(hold=h).pose for h in [False] * 5 + [True] * 4 + [False] * 3]
    for p in paused[5:9]:
        np.testing.assert_array_equal(p, free[4])
    np.testing.assert_allclose(paused[9:], free[5:8], atol=1e-12)
    assert free[7][0] > free[0][0] + 0.02  # it does move


def test_stiffness_scale_and_offset_act_through_the_reference() -> None:
    measured = np.array([0.5, 0.0, 0.3, *DOWN])
    ref = np.array([0.52, 0.0, 0.28, *DOWN])
    safe = SafeCommand(
        np.eye(3),
        np.zeros(6),
        np.zeros(6),
        stiffness_scale=0.5,
        reference_offset_base_m=np.array([0, 0, 0.01]),
    )
    out = apply_safe_command(ref, safe, measured)
    np.testing.assert_allclose(out[:3], [0.51, 0.0, 0.295])  # offset first, then half the error
    np.testing.assert_allclose(
        apply_safe_command(ref, SafeCommand(np.eye(3), np.zeros(6), np.zeros(6)), measured), ref
    )


# ----------------------------------------------------------------------------- log
@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_episode_log_round_trips(tmp_path: Any, suffix: str) -> None:
    faults = FaultConfig(dropout=((3, 5),))
    log = run_episode(SimRobot(make_env()), make_stack(), duration_s=0.3, seed=0, faults=faults)
    assert set(log.steps) == set(STEP_FIELDS)
    assert np.isnan(log.steps["measured_pose"][3]).all()
    back = EpisodeLog.load(log.save(tmp_path / f"ep{suffix}"))
    for name, value in log.steps.items():
        np.testing.assert_array_equal(back.steps[name], value, err_msg=name)
    assert back.events == log.events and back.meta["counts"] == log.counts
    assert [c["call"] for c in back.rfm_calls] == [c["call"] for c in log.rfm_calls]


# ----------------------------------------------------------------------------- real time
def test_periodic_scheduler_with_a_fake_clock() -> None:
    now = [0.0]
    slept: list[float] = []

    def clock() -> float:
        now[0] += 1e-5  # every read costs 10 µs: the spin loop terminates
        return now[0]

    def sleep(s: float) -> None:
        slept.append(s)
        now[0] += s

    sched = PeriodicScheduler(0.02, 0.001, clock=clock, sleep=sleep)
    sched.start()
    lateness, err = sched.wait()
    assert np.isnan(err) and 0 <= lateness < 1e-4
    lateness, err = sched.wait()
    assert slept[-1] == pytest.approx(0.019, abs=1e-4) and abs(err) < 1e-4 and lateness < 1e-4
    now[0] += 0.05  # the step overran: woken at ~0.07 s for the 0.04 s deadline; 0.06 s is skipped
    lateness, _ = sched.wait()
    assert lateness == pytest.approx(0.03, abs=1e-4) and sched.overruns == 1
    lateness, _ = sched.wait()
    assert lateness < 1e-4 and now[0] == pytest.approx(0.08, abs=1e-4)


def test_realtime_loop_is_not_blocked_by_a_slow_rfm() -> None:
    faults = FaultConfig(rfm_latency_spikes=((1, 2.0),))
    cfg = RuntimeConfig(clock="realtime")
    threads_before = threading.active_count()
    t0 = time.perf_counter()
    log = run_episode(SimRobot(make_env()), make_stack(), cfg, duration_s=1.0, seed=0, faults=faults)
    wall = time.perf_counter() - t0
    assert len(log) == 50 and wall < 1.0 + 1.5  # a blocking 2 s spike would push it past 3 s
    assert log.rfm_calls[0]["status"] == "adopted" and log.rfm_calls[1]["status"] == "pending"
    assert np.isfinite(log.steps["period_error_ms"][1:]).all()
    assert log.meta["realtime"]["abs_period_error_ms"]["p50"] >= 0
    assert threading.active_count() <= threads_before + 1  # the worker was told to stop


def test_robot_protocol_is_satisfied_by_the_sim_robot() -> None:
    robot = TaskEnvRobot(make_env())
    assert isinstance(robot, Robot)
    state = robot.reset(seed=0)
    assert state.is_complete() and state.time_s == 0.0
    np.testing.assert_allclose(state.tcp_pose[2], TABLE_Z + 0.02, atol=1e-3)
    robot.send(RobotCommand.hold(state.tcp_pose))
    assert robot.read_state().time_s == pytest.approx(0.02) and robot.steps == 1
    assert dataclasses.asdict(RobotCommand.hold(state.tcp_pose))["selection"].tolist() == [0.0] * 6


def test_sim_robot_renders_the_rfm_cameras_when_asked() -> None:
    from fp2_plugins.mujoco.cameras import RenderingUnavailableError

    robot = TaskEnvRobot(PressTable(TaskEnvConfig(render_images=False, image_height=16, image_width=16)))
    robot.reset(seed=0)
    try:
        images = robot.read_images(("global", "wrist"))
    except RenderingUnavailableError:
        pytest.skip("no headless GL on this machine")
    finally:
        robot.close()
    assert {k: v.shape for k, v in images.items()} == {"global": (16, 16, 3), "wrist": (16, 16, 3)}
    assert images["global"].dtype == np.uint8 and images["global"].std() > 1.0
    with pytest.raises(ValueError, match="needs cameras"):
        make_stack().make_batch(robot.read_state(), {"global": images["global"]})


def _dated(infer: Any, start_s: float) -> Any:
    return lambda batch: dataclasses.replace(infer(batch), action_start_s=start_s)


def test_chunk_timing_reaches_the_alignment() -> None:
    """A backend that dates its chunks (``RFMOutput.action_start_s``) has them aligned by that timing: a
    chunk due 0.1 s after its observation and adopted 0.1 s later starts at its first waypoint, where
    the same chunk without a date (the latency counted from chunk[0]) starts 2 waypoints in."""
    starts = {}
    for dated in (False, True):
        stack = make_stack(with_policy=False, move_m=0.03, axis=0)
        if dated:
            stack.backend.infer = _dated(stack.backend.infer, 0.1)  # type: ignore[method-assign]
        cfg = RuntimeConfig(mode="foundation_only", rfm_latency_s=0.1)
        log = run_episode(SimRobot(make_env()), stack, cfg, duration_s=0.7, seed=0)
        starts[dated] = [c["start_index"] for c in log.rfm_calls[1:]]
    assert starts == {False: [2], True: [0]}

"""Runtime benchmarks: the per-chunk and per-tick costs of the multi-rate control runtime.

``run(quick)`` returns one entry per benchmark in :data:`BENCHMARKS` (name → function of ``quick``), each
a small dict (``{"median", "p99"}`` in milliseconds for the timings); add a benchmark by adding an entry.

* ``align_spline_ms`` — one realistic chunk (H = 50 waypoints at 15 Hz, π0-like, 0.5 mm waypoint
  noise) aligned against 2 s of 50 Hz TCP history by DTW with 0.2 s inference latency, blended into the
  committed reference and re-timed by the runtime's smoothing quintic fit (:data:`RUNTIME_SPLINE
  <fp2.runtime.config.RUNTIME_SPLINE>`) from the current commanded state, resampled on the 50 Hz grid.
  Budget: ≤ 2 ms (it runs at 2 Hz beside the 50 Hz loop).
* ``retime_error_mm`` — :func:`fp2.bench.retime.retime_error_mm`: the reference's worst deviation from
  the true path (mm) over 10 seeds (2 quick) of the issue-12 scenario with 0.5 mm waypoint noise
  (``noise_max``, ``noise_mean``) and with ±3 mm chunk offsets (``offset_max``, and how far it leaves the
  two chunks' envelope: ``offset_envelope_excess``), and the speed over its median there
  (``offset_speed_ratio_min`` / ``_max``). Goals: noise ≤ 1 mm, envelope excess ≤ 0.5 mm, speed 0.5–2×.
* ``realtime_jitter_ms`` — ``{"p50", "p99"}`` of ``|actual period − 20 ms|`` of the real-time 50 Hz loop
  (:func:`fp2.runtime.run_realtime_episode`) over 30 s (5 s quick): the default-size toy RFM + ψ run at
  2 Hz in the worker thread beside it, and every period runs π_F, the safety layer, the reference and a
  full sim env step (20 law ticks of the MuJoCo arm pressing a table) inside the loop; the 2 Hz RFM
  observation renders two 64×64 cameras in the loop too. The loop asks for ``SCHED_FIFO`` priority 10
  (the RFM worker 9; ``RuntimeConfig.realtime_priority``), as a robot deployment would, and falls back to
  normal scheduling with a warning where that is not permitted. Goal: p99 ≤ 2 ms.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from fp2.bench.timing import bench_ms, single_thread
from fp2.control.alignment import align_chunk
from fp2.control.blend import blend_onto_committed
from fp2.control.quat import quat_exp
from fp2.control.spline import MotionState, retime_chunk
from fp2.runtime.config import RuntimeConfig

CHUNK_LEN = 50
CHUNK_PERIOD_S = 1.0 / 15.0
HISTORY_PERIOD_S = 1.0 / 50.0
HISTORY_LEN = 100
LATENCY_S = 0.2


def _path(t: np.ndarray) -> np.ndarray:
    """(T, 8) a wiping-like TCP path: a curve with a slowly turning orientation, plus the gripper."""
    pos = np.stack(
        [0.4 + 0.1 * np.sin(0.8 * t), 0.15 * np.cos(0.6 * t), 0.25 + 0.02 * np.sin(2.0 * t)], axis=-1
    )
    quat = quat_exp(np.stack([0.1 * np.sin(0.5 * t), 3.0 + 0.05 * t, 0.3 * t], axis=-1))
    return np.concatenate([pos, quat, 0.5 + 0.5 * np.sin(t)[:, None]], axis=1)


def bench_align_spline(quick: bool) -> dict[str, float]:
    rng = np.random.default_rng(0)
    t_obs = 5.0
    hist = _path(t_obs - HISTORY_PERIOD_S * np.arange(HISTORY_LEN - 1, -1, -1))[:, :7]
    hist[:, :3] += rng.normal(scale=3e-4, size=(HISTORY_LEN, 3))
    chunk = _path(t_obs + CHUNK_PERIOD_S * (np.arange(CHUNK_LEN) - 3))
    chunk[:, :3] += rng.normal(scale=5e-4, size=(CHUNK_LEN, 3))  # a learned chunk's noise
    now = _path(np.array([t_obs + LATENCY_S]))[0]
    start = MotionState(
        now[:3], now[3:7], vel=[0.08, 0.0, 0.01], ang_vel=[0.0, 0.0, 0.3], gripper=float(now[7])
    )
    runtime = RuntimeConfig()
    align_cfg = runtime.alignment
    spline_cfg = dataclasses.replace(runtime.spline, rate_hz=50.0)
    old = _path(t_obs - 0.3 + CHUNK_PERIOD_S * np.arange(CHUNK_LEN))  # the chunk being executed
    committed = retime_chunk(old, CHUNK_PERIOD_S, config=spline_cfg)

    def one_chunk() -> object:
        res = align_chunk(
            chunk, CHUNK_PERIOD_S, hist, HISTORY_PERIOD_S, LATENCY_S, align_cfg, chunk_start_s=-0.2
        )
        times = res.first_waypoint_delay_s + res.chunk_period_s * np.arange(len(res.aligned_chunk))
        waypoints = blend_onto_committed(res.aligned_chunk, times, committed, 0.5, spline_cfg.blend_window_s)
        traj = retime_chunk(
            waypoints,
            res.chunk_period_s,
            first_waypoint_delay_s=res.first_waypoint_delay_s,
            start=start,
            config=spline_cfg,
        )
        return traj.sample_grid()

    with single_thread():
        return bench_ms(one_chunk, iters=50 if quick else 500, warmup=5 if quick else 50)


def bench_retime_error(quick: bool) -> dict[str, float]:
    from fp2.bench.retime import retime_error_mm

    return retime_error_mm(seeds=2 if quick else 10)


def _press_env() -> Any:
    """A table-pressing task env (the sim robot of the jitter benchmark), rendering 64×64 cameras."""
    from fp2_plugins.mujoco.arm import SceneConfig, pusher_tool, sliding_contact_xml, table_xml
    from fp2_plugins.mujoco.task_env import SceneSpec, TaskEnv, TaskEnvConfig

    class PressTable(TaskEnv):
        def scene(self) -> SceneSpec:
            contact = sliding_contact_xml("tool_tip", "table", body1="tool_mount", body2="table")
            return SceneSpec(
                tool=pusher_tool(), worldbody=table_xml(0.3), contact=contact, scene=SceneConfig()
            )

        def reset_task(self, rng: np.random.Generator) -> np.ndarray:
            return np.array([0.45, 0.0, 0.32, 0.0, 1.0, 0.0, 0.0])

        def is_success(self) -> bool:
            return False

        def expert_action(self) -> np.ndarray:
            return self.hold_action()

    cfg = TaskEnvConfig(render_images=False, episode_steps=10**7, image_height=64, image_width=64)
    return PressTable(cfg)


def _jitter_stack() -> Any:
    import torch

    from fp2.compressor import CompressorConfig, ContextCompressor
    from fp2.force_policy import ForcePolicy, make_force_policy_config
    from fp2.runtime import PolicyStack
    from fp2_adapters.toy.backend import ToyBackend

    backend = ToyBackend.create(seed=0)
    h = backend.chunk_length
    delta_mean = torch.zeros(h, 6)
    delta_mean[:, 2] = -0.01 * torch.arange(h) / (h - 1)  # every chunk: 1 cm down from the observed pose
    backend.set_normalization(delta_mean=delta_mean, delta_std=torch.full((h, 6), 1e-4))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        psi = ContextCompressor(CompressorConfig(token_dim=backend.token_dim, latent_dim=64, num_heads=4))
        policy = ForcePolicy(make_force_policy_config("fp2", z_dim=64))
    return PolicyStack(backend, psi, policy, instruction="press the table")


def realtime_jitter(quick: bool, **overrides: Any) -> dict[str, Any]:
    """One real-time episode; returns the |period error| summary and the log's meta (for reports)."""
    from fp2.robots.sim import TaskEnvRobot
    from fp2.runtime import RuntimeConfig, run_realtime_episode

    config = RuntimeConfig(**{"clock": "realtime", "torch_threads": 1, "realtime_priority": 10, **overrides})
    robot = TaskEnvRobot(_press_env())
    try:
        log = run_realtime_episode(robot, _jitter_stack(), config, duration_s=5.0 if quick else 30.0, seed=0)
    finally:
        robot.close()
    return {"summary": log.meta["realtime"], "counts": log.counts, "stages": log.stage_latency_ms()}


def bench_realtime_jitter(quick: bool) -> dict[str, float]:
    with single_thread():
        summary = realtime_jitter(quick)["summary"]["abs_period_error_ms"]
    return {"p50": round(summary["p50"], 4), "p99": round(summary["p99"], 4)}


BENCHMARKS: dict[str, Callable[[bool], dict[str, float]]] = {
    "align_spline_ms": bench_align_spline,
    "retime_error_mm": bench_retime_error,
    "realtime_jitter_ms": bench_realtime_jitter,
}


def run(quick: bool = False) -> dict[str, Any]:
    """``{name: {"median", "p99"}}`` for every benchmark in :data:`BENCHMARKS`."""
    return {name: fn(quick) for name, fn in BENCHMARKS.items()}

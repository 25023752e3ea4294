"""Re-timing error of the 50 Hz reference under noisy, disagreeing and late-start chunks (issue 12).

A receding-horizon run through the public API: :class:`~fp2.runtime.reference.ReferenceGenerator`
stepped at 50 Hz on a 0.1 m/s curved path that starts from rest (:func:`true_pose`); ``n_chunks`` chunks
of ``chunk_len`` waypoints at 15 Hz are predicted one every ``every_s`` from observations at
``t_obs = i · every_s`` and adopted ``latency_s`` later (the first one at once, as the runtime's primed
first call), each from the commanded state of the old one; the alignment history is the reference itself
(a robot that tracks it). A chunk is the true path from ``t_obs + chunk_start_s`` on, plus i.i.d.
per-axis waypoint noise (``noise_mm``) and one constant offset per chunk (``±offset_mm`` per axis, signs
at random: consecutive chunks disagree by up to twice that) — except the first, which starts the motion
from rest and is clean.

Measured from the second adoption on, with the trajectory sampled at 1 kHz between the 50 Hz steps:
deviation from the true path, how far the reference leaves the envelope of the current and the previous
chunk's offsets, and the speed relative to its median; and per adoption the start-index error against
the waypoint actually due.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from fp2.control.quat import quat_exp, quat_multiply
from fp2.runtime.config import RuntimeConfig
from fp2.runtime.reference import ReferenceGenerator

_DOWN = np.array([0.0, 1.0, 0.0, 0.0])
_DENSE_HZ = 1000.0


RAMP_S = 0.8
"""The path starts from rest and reaches full speed at this time (the second adoption of the default
scenario), as an arm waiting at its reset pose would."""


def _progress(t: np.ndarray) -> np.ndarray:
    """Path time s(t): 0 before the start, then a C² ramp ds/dt = smoothstep(t / RAMP_S) up to 1."""
    x = np.clip(t / RAMP_S, 0.0, 1.0)
    return np.where(t < RAMP_S, RAMP_S * x**4 * (2.5 - 3.0 * x + x**2), t - 0.5 * RAMP_S)


def true_pose(t_s: np.ndarray) -> np.ndarray:
    """(T, 7) the true path: a 0.2 m-radius arc at 0.1 m/s with a slow z wave and a slowly turning tool."""
    s = _progress(np.asarray(t_s, dtype=np.float64).reshape(-1))
    pos = np.stack(
        [0.45 + 0.2 * np.sin(0.5 * s), 0.2 * (1.0 - np.cos(0.5 * s)), 0.3 + 0.01 * np.sin(1.5 * s)], axis=-1
    )
    quat = quat_multiply(_DOWN, quat_exp(np.stack([0.05 * np.sin(s), 0 * s, 0.2 * s], axis=-1)))
    return np.concatenate([pos, quat], axis=1)


@dataclass(frozen=True)
class RetimeScenario:
    """One receding-horizon run (see the module docstring); times in s, noise/offset in mm.

    ``timestamped``: the chunks are adopted with their timing (``chunk_start_s``); False: without, as the
    runtime did before chunks carried times."""

    n_chunks: int = 6
    chunk_len: int = 50
    chunk_period_s: float = 1.0 / 15.0
    every_s: float = 0.5
    latency_s: float = 0.3
    noise_mm: float = 0.0
    offset_mm: float = 0.0
    chunk_start_s: float = 0.0
    timestamped: bool = True
    seed: int = 0


@dataclass(frozen=True)
class RetimeRun:
    """Result of :func:`run_scenario`.

    Attributes:
        t_s: (T,) dense (1 kHz) sample times over the measured window.
        pos: (T, 3) reference position (m). vel: (T, 3) its velocity (m/s).
        truth: (T, 3) true path position. env_lo, env_hi: (T, 3) envelope of the current and previous
            chunk's offsets around the truth.
        start_index_error: (n_chunks,) adopted start index − the index of the first waypoint due at or
            after the adoption time.
    """

    t_s: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    truth: np.ndarray
    env_lo: np.ndarray
    env_hi: np.ndarray
    start_index_error: np.ndarray

    @property
    def deviation_mm(self) -> np.ndarray:
        """(T,) distance of the reference from the true path, mm."""
        return np.linalg.norm(self.pos - self.truth, axis=1) * 1e3

    @property
    def envelope_excess_mm(self) -> np.ndarray:
        """(T,) largest per-axis distance outside the two chunks' envelope, mm (0 inside)."""
        out = np.maximum(self.env_lo - self.pos, self.pos - self.env_hi)
        return np.maximum(out.max(axis=1), 0.0) * 1e3

    @property
    def speed_ratio(self) -> np.ndarray:
        """(T,) speed over its median in the measured window."""
        speed = np.linalg.norm(self.vel, axis=1)
        return speed / np.median(speed)


def run_scenario(scenario: RetimeScenario, config: RuntimeConfig | None = None) -> RetimeRun:
    """Drive a ReferenceGenerator through ``scenario`` (see the module docstring)."""
    sc = scenario
    cfg = config or RuntimeConfig()
    dt = cfg.policy_period_s
    rng = np.random.default_rng(sc.seed)
    steps_per_chunk = round(sc.every_s / dt)
    latency_steps = round(sc.latency_s / dt)
    if abs(steps_per_chunk * dt - sc.every_s) > 1e-9 or abs(latency_steps * dt - sc.latency_s) > 1e-9:
        raise ValueError(f"RetimeScenario: every_s and latency_s must be multiples of {dt} s")
    offsets = rng.choice([-sc.offset_mm, sc.offset_mm], size=(sc.n_chunks, 3)) * 1e-3
    offsets[0] = 0.0
    adopt_step = {0: 0} | {i * steps_per_chunk + latency_steps: i for i in range(1, sc.n_chunks)}
    n_steps = (sc.n_chunks - 1) * steps_per_chunk + latency_steps + steps_per_chunk
    k_hist = cfg.alignment_history_steps

    gen = ReferenceGenerator(cfg)
    gen.reset(true_pose(np.zeros(1))[0], None)
    # 50 Hz poses the arm was sent up to step k (index k + k_hist − 1): the path before the start.
    sent = list(true_pose(dt * np.arange(-k_hist + 1, 1)))
    t_dense, pos, vel, env_lo, env_hi, errors = [], [], [], [], [], []
    current = -1
    measure_from = steps_per_chunk + latency_steps
    for k in range(n_steps):
        if k in adopt_step:
            i = adopt_step[k]
            obs_step = i * steps_per_chunk
            t_obs = obs_step * dt
            chunk = true_pose(t_obs + sc.chunk_start_s + sc.chunk_period_s * np.arange(sc.chunk_len))
            noise = rng.normal(scale=sc.noise_mm * 1e-3, size=(sc.chunk_len, 3))
            if i > 0:  # the first chunk starts the motion from rest: clean, and not measured
                chunk[:, :3] += offsets[i] + noise
            hist = np.stack(sent[obs_step : obs_step + k_hist])
            latency = (k - obs_step) * dt
            timing = {"chunk_start_s": sc.chunk_start_s} if sc.timestamped else {}
            adoption = gen.adopt(chunk, sc.chunk_period_s, hist, latency, **timing)
            due = math.ceil((latency - sc.chunk_start_s) / sc.chunk_period_s - 1e-9)
            errors.append(adoption.start_index - max(due, 0))
            current = i
        if k >= measure_from and gen.traj is not None:
            ts = gen.clock_s + np.arange(round(_DENSE_HZ * dt)) / _DENSE_HZ
            g = gen.traj.sample_many(ts)
            t_dense.append(k * dt + ts - gen.clock_s)
            pos.append(g.pos)
            vel.append(g.vel)
            pair = offsets[[max(current - 1, 0), current]]
            env_lo.append(np.tile(pair.min(axis=0), (len(ts), 1)))
            env_hi.append(np.tile(pair.max(axis=0), (len(ts), 1)))
        ref = gen.next(hold=False)
        sent.append(ref.pose)
    t = np.concatenate(t_dense)
    truth = true_pose(t)[:, :3]
    return RetimeRun(
        t_s=t,
        pos=np.concatenate(pos),
        vel=np.concatenate(vel),
        truth=truth,
        env_lo=truth + np.concatenate(env_lo),
        env_hi=truth + np.concatenate(env_hi),
        start_index_error=np.asarray(errors, dtype=np.int64),
    )


def late_start_sweep(
    starts_s: np.ndarray,
    latencies_s: np.ndarray,
    base: RetimeScenario | None = None,
    config: RuntimeConfig | None = None,
) -> np.ndarray:
    """(len(starts_s), len(latencies_s)) largest |start-index error| over a run's adoptions, per case
    (``base`` with its ``chunk_start_s`` and ``latency_s`` swept)."""
    base = base or RetimeScenario()
    out = np.zeros((len(starts_s), len(latencies_s)), dtype=np.int64)
    for a, start in enumerate(starts_s):
        for b, latency in enumerate(latencies_s):
            sc = dataclasses.replace(base, chunk_start_s=float(start), latency_s=float(latency))
            out[a, b] = np.abs(run_scenario(sc, config).start_index_error).max()
    return out


LATE_STARTS_S = np.round(np.arange(16) * 0.01, 2)
"""The late-start sweep: chunk[0] due 0.00 … 0.15 s after its observation."""
LATENCIES_S = np.array([0.1, 0.2, 0.3, 0.4, 0.5])


def retime_error_mm(seeds: int = 5, timestamped: bool = True) -> dict[str, float]:
    """The ``retime_error_mm`` bench key: worst case over ``seeds`` runs of the noise and offset cases."""
    noise = [
        run_scenario(RetimeScenario(noise_mm=0.5, seed=s, timestamped=timestamped)) for s in range(seeds)
    ]
    offset = [
        run_scenario(RetimeScenario(offset_mm=3.0, seed=s, timestamped=timestamped)) for s in range(seeds)
    ]
    ratio = np.concatenate([r.speed_ratio for r in offset])
    return {
        "noise_max": round(max(float(r.deviation_mm.max()) for r in noise), 3),
        "noise_mean": round(float(np.mean([r.deviation_mm.mean() for r in noise])), 3),
        "offset_max": round(max(float(r.deviation_mm.max()) for r in offset), 3),
        "offset_envelope_excess": round(max(float(r.envelope_excess_mm.max()) for r in offset), 3),
        "offset_speed_ratio_min": round(float(ratio.min()), 3),
        "offset_speed_ratio_max": round(float(ratio.max()), 3),
    }


if __name__ == "__main__":
    import json
    import sys

    # --untimed: adopt chunks without their timing (e.g. to measure a runtime that cannot take it)
    timed = "--untimed" not in sys.argv
    report: dict[str, float] = retime_error_mm(seeds=10, timestamped=timed)
    sweep = late_start_sweep(LATE_STARTS_S, LATENCIES_S, RetimeScenario(timestamped=timed))
    report["late_start_cases"] = int(sweep.size)
    report["late_start_cases_off_by_more_than_1"] = int((sweep > 1).sum())
    report["late_start_max_error"] = int(sweep.max())
    print(json.dumps(report, indent=2))

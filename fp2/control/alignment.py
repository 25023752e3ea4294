"""Waypoint dropout: align a new RFM action chunk with the robot's recent motion by open-end DTW.

The RFM predicts a chunk from an observation taken ``inference_latency_s`` ago; meanwhile the arm kept
moving. :func:`align_chunk` finds the chunk index that matches the newest recorded TCP pose, adds the
steps that elapsed during inference, and drops the waypoints before that point.

Timing convention: ``recent_poses[-1]`` is the pose measured at the observation time (the proprio the
RFM saw) and ``inference_latency_s`` is the time from then until the chunk starts executing. A caller
whose history already ends "now" passes ``inference_latency_s=0``.

Exact chunk timing: a chunk whose waypoints carry times passes ``chunk_start_s``, the time of
``chunk[0]`` after the observation. The arm's place in the chunk at the observation is then the
timestamped index ``−chunk_start_s / chunk_period_s`` (negative when the chunk starts later), so the
latency is never counted on top of the chunk's own delay — DTW cannot tell "the arm is at chunk[0]" from
"before chunk[0]" (its open begin maps both onto index 0), and at rest or between disagreeing chunks its
match is ambiguous by a waypoint or more. DTW overrides the timestamps only when its match is clearly
better (by ``AlignmentConfig.timestamp_margin_m`` per history sample): the arm is demonstrably elsewhere
along the chunk.

DTW (symmetric steps; open begin and open end on the chunk side, i.e. subsequence DTW) runs between
the last ``history_window`` recorded poses — resampled onto the chunk period first, so both sequences share a
time step — and the first ``chunk_window`` chunk poses. The cost of a pair is
``‖Δp‖ + rot_weight·angle(q_a, q_b) + vel_weight·‖Δv‖`` (metres, radians, m/s), with the angle
invariant to the quaternion double cover. The whole history must be matched, but it may start at any
chunk index: the chunk can begin before the history window (long latency, short history) or after it
(the early history then maps onto chunk[0]). Every path visits at least one cell per history sample,
so raw accumulated costs are comparable across end indices without length normalisation (which would
favour later ends).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fp2.control import retime_kernels
from fp2.control.quat import quat_normalize


@dataclass(frozen=True)
class AlignmentConfig:
    """Weights and windows of :func:`align_chunk`.

    Attributes:
        history_window: recorded poses (after resampling to the chunk period) used by DTW.
        chunk_window: leading chunk poses that may be matched to the newest recorded pose.
        rot_weight: metres of cost per radian of rotation difference.
        vel_weight: metres of cost per m/s of linear-velocity difference (0 disables the term).
        timestamp_margin_m: for a chunk with waypoint times, DTW overrides the timestamps only when its
            match is better than the timestamped index by more than this per history sample (m).
    """

    history_window: int = 20
    chunk_window: int = 20
    rot_weight: float = 0.1
    vel_weight: float = 0.1
    timestamp_margin_m: float = 0.005

    def __post_init__(self) -> None:
        if self.history_window < 1 or self.chunk_window < 1:
            raise ValueError(
                f"AlignmentConfig: history_window={self.history_window}, chunk_window={self.chunk_window}; "
                "expected >= 1"
            )
        if not (self.rot_weight >= 0 and self.vel_weight >= 0 and self.timestamp_margin_m >= 0):
            raise ValueError(
                f"AlignmentConfig: weights and margin must be >= 0, got {self.rot_weight}, "
                f"{self.vel_weight}, {self.timestamp_margin_m}"
            )


@dataclass(frozen=True)
class AlignmentResult:
    """Where a chunk starts.

    Attributes:
        start_index: first kept chunk index (``matched_index`` + ceil(elapsed_steps)), clipped to H − 1.
        matched_index: chunk index that DTW matched to the newest recorded pose.
        cost: accumulated DTW cost at ``matched_index`` divided by the history length (m per sample).
        aligned_chunk: ``(H − start_index, 7|8)`` the kept waypoints, in the chunk's layout.
        chunk_period_s: sample period of the chunk.
        elapsed_steps: ``inference_latency_s / chunk_period_s`` (fractional).
        first_waypoint_delay_s: time from now until ``aligned_chunk[0]`` is due, in [0, chunk_period_s]
            (later when the whole chunk starts after now).
        end_costs: ``(chunk_window,)`` accumulated DTW cost of ending at each chunk index (diagnostics).
        exhausted: the latency-shifted start fell past the chunk's end; only its last waypoint is kept.
    """

    start_index: int
    matched_index: int
    cost: float
    aligned_chunk: np.ndarray
    chunk_period_s: float
    elapsed_steps: float
    first_waypoint_delay_s: float
    end_costs: np.ndarray
    exhausted: bool


def _poses(x: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] not in (7, 8) or len(a) == 0:
        raise ValueError(
            f"{name}: expected (N, 7) or (N, 8) TCP poses (x, y, z, qw, qx, qy, qz[, gripper]) with N >= 1, "
            f"got shape {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains NaN or Inf")
    return a


def resample_poses(poses: np.ndarray, period_s: float, new_period_s: float, max_samples: int) -> np.ndarray:
    """Resample a pose history ``(K, 7)`` (newest last) onto ``new_period_s``, newest sample kept.

    Positions are interpolated linearly and orientations by slerp; at most ``max_samples`` of the most
    recent samples are returned (fewer when the history is shorter than that span).
    """
    k = len(poses)
    span = (k - 1) * period_s
    n = min(max_samples, math.floor(span / new_period_s + 1e-9) + 1)
    # Sample times relative to the oldest pose, ascending, ending at the newest pose.
    t = span - new_period_s * np.arange(n - 1, -1, -1, dtype=np.float64)
    if k == 1:
        return poses[:1, :7].copy()
    u = t / period_s
    i0 = np.clip(np.floor(u).astype(np.int64), 0, k - 2)
    f = np.clip(u - i0, 0.0, 1.0)
    pos = poses[i0, :3] * (1.0 - f)[:, None] + poses[i0 + 1, :3] * f[:, None]
    quat = retime_kernels.slerp_rows(poses[i0, 3:7], poses[i0 + 1, 3:7], f)
    return np.concatenate([pos, quat], axis=1)


def dtw_open_end(cost: np.ndarray) -> np.ndarray:
    """Accumulated DTW cost ``D[K−1, :]`` for a ``(K, M)`` pair-cost matrix; row 0 may start at any column.

    Steps (1, 1), (1, 0), (0, 1), each adding the cost of the cell entered. Each row is one pass: with
    ``m_j = c_ij + min(D[i−1, j−1], D[i−1, j])`` and row prefix sums ``P``, the horizontal recursion
    ``D_ij = min(m_j, D_i,j−1 + c_ij)`` is ``P_j + cummin(m − P)_j`` (a compiled loop,
    :func:`fp2.control.retime_kernels.dtw_open_end`).
    """
    return retime_kernels.dtw_open_end(cost)


def align_chunk(
    chunk_poses: np.ndarray,
    chunk_period_s: float,
    recent_poses: np.ndarray,
    recent_period_s: float,
    inference_latency_s: float,
    config: AlignmentConfig | None = None,
    *,
    chunk_start_s: float | None = None,
) -> AlignmentResult:
    """Drop the chunk waypoints that the arm has already passed (see the module docstring).

    Args:
        chunk_poses: ``(H, 7|8)`` predicted TCP poses (x, y, z, qw, qx, qy, qz[, gripper]), base frame.
        chunk_period_s: time between chunk waypoints (e.g. 1/15 s).
        recent_poses: ``(K, 7|8)`` measured TCP poses, oldest first, newest at the observation time.
        recent_period_s: time between recorded poses (e.g. 1/50 s); may differ from the chunk's.
        inference_latency_s: time from the newest recorded pose until the chunk starts executing.
        config: DTW weights and windows.
        chunk_start_s: time of ``chunk_poses[0]`` after the observation (s), when the chunk carries its
            waypoints' times; None: unknown (DTW alone places the arm in the chunk).
    """
    cfg = config or AlignmentConfig()
    chunk = _poses(chunk_poses, "chunk_poses")
    recent = _poses(recent_poses, "recent_poses")
    for name, v in (("chunk_period_s", chunk_period_s), ("recent_period_s", recent_period_s)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name}={v}: expected a finite period > 0 (s)")
    if not (math.isfinite(inference_latency_s) and inference_latency_s >= 0):
        raise ValueError(f"inference_latency_s={inference_latency_s}: expected a finite time >= 0 (s)")
    if chunk_start_s is not None and not math.isfinite(chunk_start_s):
        raise ValueError(f"chunk_start_s={chunk_start_s}: expected a finite time (s) or None")

    hist = resample_poses(recent, recent_period_s, chunk_period_s, cfg.history_window)
    hist[:, 3:7] = quat_normalize(hist[:, 3:7])
    win = chunk[: cfg.chunk_window, :7].copy()
    win[:, 3:7] = quat_normalize(win[:, 3:7])

    # Pair costs (history rows × chunk columns), then the DTW over them.
    use_vel = cfg.vel_weight > 0 and len(hist) > 1 and len(win) > 1
    cost = retime_kernels.pair_costs(
        hist, win, chunk_period_s, cfg.rot_weight, cfg.vel_weight if use_vel else 0.0
    )
    end_costs = dtw_open_end(cost)
    matched = int(np.argmin(end_costs))
    elapsed = inference_latency_s / chunk_period_s
    # The (fractional) chunk index the arm was at at the observation.
    phase = float(matched)
    if chunk_start_s is not None:
        timed = -chunk_start_s / chunk_period_s
        j = min(max(round(timed), 0), len(end_costs) - 1)
        if (end_costs[j] - end_costs[matched]) / len(hist) <= cfg.timestamp_margin_m:
            phase = timed
    start = max(math.ceil(phase + elapsed - 1e-9), 0)
    h = len(chunk)
    exhausted = start > h - 1
    if exhausted:
        start = h - 1
        delay = chunk_period_s  # reach the final waypoint one period from now rather than jump to it
    else:
        delay = max((start - phase) * chunk_period_s - inference_latency_s, 0.0)
        if start > 0:
            delay = min(delay, chunk_period_s)
    return AlignmentResult(
        start_index=start,
        matched_index=matched,
        cost=float(end_costs[matched]) / len(hist),
        aligned_chunk=chunk[start:].copy(),
        chunk_period_s=float(chunk_period_s),
        elapsed_steps=float(elapsed),
        first_waypoint_delay_s=float(delay),
        end_costs=end_costs,
        exhausted=bool(exhausted),
    )

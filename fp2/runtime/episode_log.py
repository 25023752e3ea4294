"""``EpisodeLog``: everything one runtime episode did, per 50 Hz step, for evaluation and debugging.

Per-step arrays (``log.steps[name]``, first axis T) are listed in :data:`STEP_FIELDS` with shape, unit and
frame. Besides them a log holds ``events`` (safety interventions and runtime faults, one dict each:
``step``, ``time_s``, ``source`` = ``"safety" | "runtime"``, ``kind``, ``detail``), ``rfm_calls`` (one dict
per RFM + ψ call: when it was observed and adopted, its latency, stage timings and alignment result; see
:data:`RFM_CALL_FIELDS`) and ``meta`` (mode, clock, config, backend, counts, the robot's summary such as
``success`` / ``score`` / ``failure_category``).

Missing values are NaN in float arrays (a dropped sensor sample, π_F not run). :meth:`EpisodeLog.save`
writes ``.json`` (strict JSON: NaN → null) or ``.npz`` (arrays as is + the rest as a JSON string);
:meth:`EpisodeLog.load` reads both back.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fp2.bench.timing import percentile

STEP_FIELDS: dict[str, tuple[tuple[int, ...], str, str]] = {
    "step": ((), "int64", "50 Hz step index"),
    "time_s": ((), "float64", "robot clock at the start of the step (s)"),
    "sample_fault": (
        (),
        "str",
        "'' | 'dropout' | 'nan_wrench' | 'incomplete': what was wrong with the sample",
    ),
    "measured_pose": ((7,), "float64", "measured TCP pose, base frame (m, wxyz)"),
    "measured_gripper": ((), "float64", "measured gripper opening [0, 1]"),
    "measured_wrench_tcp": ((6,), "float64", "measured robot-on-environment wrench, TCP frame (N, N m)"),
    "measured_wrench_base": ((6,), "float64", "the same in the base frame"),
    "trajectory_pose": ((7,), "float64", "reference from the chunk trajectory (or a_F), before safety"),
    "reference_pose": ((7,), "float64", "reference sent to the robot (after offset / stiffness blend)"),
    "gripper_command": ((), "float64", "gripper command sent [0, 1]"),
    "policy_sigma": ((3, 3), "float64", "π_F's Σ relative to the TCP (NaN when π_F gave nothing)"),
    "policy_selection": ((6,), "float64", "π_F's S probabilities in Σ"),
    "policy_wrench": ((6,), "float64", "π_F's Ŵ in Σ, robot-on-environment (N, N m), after fault injection"),
    "policy_status": ((), "str", "'ok' | 'no_context' | 'error' | 'off' (foundation_only)"),
    "safe_sigma": ((3, 3), "float64", "Σ after the safety layer"),
    "safe_selection": ((6,), "float64", "S after the safety layer (0/1)"),
    "safe_wrench": ((6,), "float64", "Ŵ after the safety layer (N, N m)"),
    "stiffness_scale": (
        (),
        "float64",
        "stiffness scale applied via the reference (safety's, recovery-ramped)",
    ),
    "hold_reference": ((), "bool", "safety froze the reference"),
    "reference_offset": ((3,), "float64", "safety retreat offset added to the reference (m, base)"),
    "safety_mode": ((), "str", "nominal | watchdog | bad_policy | stale | bad_sensor"),
    "chunk_call": ((), "int64", "RFM call whose chunk the reference comes from (-1: none yet)"),
    "rfm_call_issued": ((), "int64", "RFM call observed at this step (-1: none)"),
    "rfm_ms": ((), "float64", "wall time of the RFM call adopted at this step (NaN otherwise)"),
    "psi_ms": ((), "float64", "wall time of ψ + π_F's context branch for that call"),
    "pi_ms": ((), "float64", "wall time of π_F"),
    "safety_ms": ((), "float64", "wall time of the safety layer"),
    "reference_ms": ((), "float64", "wall time of chunk alignment + spline + reference sampling"),
    "robot_ms": ((), "float64", "wall time of Robot.send (a sim executes the 20 law ticks in it)"),
    "step_ms": ((), "float64", "wall time of the whole step including the robot"),
    "period_error_ms": ((), "float64", "real-time: actual period − nominal (NaN in sim-time mode)"),
    "lateness_ms": ((), "float64", "real-time: loop start − deadline (NaN in sim-time mode)"),
}

RFM_CALL_FIELDS: tuple[str, ...] = (
    "call", "obs_step", "obs_time_s", "status", "adopted_step", "latency_s", "rfm_ms", "psi_ms",
    "align_ms", "spline_ms", "start_index", "matched_index", "exhausted", "align_cost", "wall_s", "error",
)  # fmt: skip
"""Keys of each ``rfm_calls`` entry; ``status`` is ``adopted | failed | pending`` (still running at the end);
``latency_s`` is adoption time − observation time; ``wall_s`` the worker's wall time (real-time mode)."""


def _nan_to_none(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, list):
        return [_nan_to_none(v) for v in x]
    if isinstance(x, dict):
        return {k: _nan_to_none(v) for k, v in x.items()}
    return x


def _none_to_nan(x: Any) -> Any:
    if x is None:
        return math.nan
    if isinstance(x, list):
        return [_none_to_nan(v) for v in x]
    return x


class EpisodeLogBuilder:
    """Collects rows during an episode; :meth:`finish` stacks them into an :class:`EpisodeLog`."""

    def __init__(self) -> None:
        self._rows: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []
        self.rfm_calls: list[dict[str, Any]] = []

    def add_step(self, row: Mapping[str, Any]) -> None:
        missing = set(STEP_FIELDS) - set(row)
        if missing:
            raise KeyError(f"EpisodeLogBuilder.add_step: row lacks {sorted(missing)}")
        self._rows.append(dict(row))

    def event(self, step: int, time_s: float, source: str, kind: str, detail: str) -> None:
        self.events.append(
            {"step": int(step), "time_s": float(time_s), "source": source, "kind": kind, "detail": detail}
        )

    def new_call(self, call: int, obs_step: int, obs_time_s: float) -> dict[str, Any]:
        rec: dict[str, Any] = {k: None for k in RFM_CALL_FIELDS}
        rec.update(call=call, obs_step=obs_step, obs_time_s=obs_time_s, status="pending")
        self.rfm_calls.append(rec)
        return rec

    def finish(self, meta: Mapping[str, Any]) -> EpisodeLog:
        steps: dict[str, np.ndarray] = {}
        for name, (shape, dtype, _) in STEP_FIELDS.items():
            if not self._rows:
                steps[name] = np.zeros((0, *shape), dtype=str if dtype == "str" else dtype)
                continue
            values = [r[name] for r in self._rows]
            if dtype == "str":
                steps[name] = np.array([str(v) for v in values], dtype=str)
            else:
                steps[name] = np.asarray(values, dtype=dtype).reshape(len(values), *shape)
        return EpisodeLog(
            steps=steps, events=list(self.events), rfm_calls=list(self.rfm_calls), meta=dict(meta)
        )


@dataclass
class EpisodeLog:
    """One episode (see the module docstring). ``steps[name]`` has shape ``(T, *STEP_FIELDS[name][0])``."""

    steps: dict[str, np.ndarray]
    events: list[dict[str, Any]] = field(default_factory=list)
    rfm_calls: list[dict[str, Any]] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.steps["step"])

    @property
    def counts(self) -> dict[str, int]:
        """``{"steps", "rfm_calls", "policy_calls", "law_ticks"}`` of the episode."""
        return dict(self.meta.get("counts", {}))

    def events_of(self, kind: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e["kind"] == kind]

    def force_norm_n(self) -> np.ndarray:
        """(T,) measured force norm (N); NaN where the sample was missing."""
        return np.linalg.norm(self.steps["measured_wrench_base"][:, :3], axis=1)

    def stage_latency_ms(self) -> dict[str, dict[str, float]]:
        """``{stage: {"median", "p99", "max"}}`` over the finite samples of every ``*_ms`` step field."""
        out: dict[str, dict[str, float]] = {}
        for name in ("rfm_ms", "psi_ms", "pi_ms", "safety_ms", "reference_ms", "robot_ms", "step_ms"):
            x = self.steps[name]
            x = [float(v) for v in x[np.isfinite(x)]]
            if x:
                out[name[:-3]] = {
                    "median": float(np.median(x)),
                    "p99": percentile(x, 0.99),
                    "max": max(x),
                }
        return out

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        """Strict-JSON-able dict (NaN → None)."""
        steps = {k: v.tolist() for k, v in self.steps.items()}
        return _nan_to_none(
            {"steps": steps, "events": self.events, "rfm_calls": self.rfm_calls, "meta": self.meta}
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EpisodeLog:
        steps: dict[str, np.ndarray] = {}
        raw = data["steps"]
        unknown = sorted(set(raw) - set(STEP_FIELDS))
        if unknown:
            raise ValueError(f"EpisodeLog.from_dict: unknown step fields {unknown}")
        for name, (shape, dtype, _) in STEP_FIELDS.items():
            values = raw[name]
            if dtype == "str":
                steps[name] = np.array(values, dtype=str)
            elif dtype == "float64":
                steps[name] = np.asarray(_none_to_nan(values), dtype=np.float64).reshape(len(values), *shape)
            else:
                steps[name] = np.asarray(values, dtype=dtype).reshape(len(values), *shape)
        return cls(
            steps=steps,
            events=list(data["events"]),
            rfm_calls=list(data["rfm_calls"]),
            meta=dict(data["meta"]),
        )

    def save(self, path: str | os.PathLike[str], *, extra: Mapping[str, np.ndarray] | None = None) -> Path:
        """Write ``path`` (``.json`` or ``.npz``). ``extra`` arrays (``.npz`` only; names that are not step
        fields) are stored beside the log for the caller's own use; :meth:`load` ignores them."""
        p = Path(path)
        extra = dict(extra or {})
        clash = sorted(set(extra) & {*STEP_FIELDS, "__rest__"})
        if clash or (extra and p.suffix != ".npz"):
            raise ValueError(
                f"EpisodeLog.save: extra arrays need an .npz path and new names (clash: {clash})"
            )
        if p.suffix == ".json":
            p.write_text(json.dumps(self.to_dict(), allow_nan=False))
        elif p.suffix == ".npz":
            rest = json.dumps(
                _nan_to_none({"events": self.events, "rfm_calls": self.rfm_calls, "meta": self.meta})
            )
            np.savez_compressed(p, __rest__=np.array(rest), **self.steps, **extra)
        else:
            raise ValueError(f"EpisodeLog.save: {p} must end in .json or .npz")
        return p

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> EpisodeLog:
        p = Path(path)
        if p.suffix == ".json":
            return cls.from_dict(json.loads(p.read_text()))
        if p.suffix == ".npz":
            with np.load(p, allow_pickle=False) as z:
                rest = json.loads(str(z["__rest__"]))
                steps = {k: z[k] for k in STEP_FIELDS}
            return cls(steps=steps, events=rest["events"], rfm_calls=rest["rfm_calls"], meta=rest["meta"])
        raise ValueError(f"EpisodeLog.load: {p} must end in .json or .npz")


__all__ = ["RFM_CALL_FIELDS", "STEP_FIELDS", "EpisodeLog", "EpisodeLogBuilder"]

"""What one evaluation trial produces, and how trials of one method summarise into the paper's metrics."""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fp2.metrics import mean_nfe, wilson_interval

FAILURE_ORDER = (
    "position_error",
    "lost_contact",
    "insufficient_force",
    "excess_force_jam",
    "unstable_contact",
)
NFE_SIGMA_FLOOR_N = 0.5  # sim F/T is noise-free; 0.5 N is the order of a real flange sensor's noise


@dataclass(frozen=True)
class TrialResult:
    """One rollout. ``forces_tcp`` is the measured robot-on-environment force (T, 3) in N at 50 Hz."""

    task: str
    method: str
    trial: int
    seed: int
    success: bool
    score: float  # 1/0 for SR tasks, completion fraction for CR tasks
    failure_category: str | None
    reached_contact_phase: bool
    forces_tcp: np.ndarray
    latency_ms: dict[str, float] = field(default_factory=dict)
    safety_events: dict[str, int] = field(default_factory=dict)
    steps: int = 0
    # Safety-layer events and log messages of this trial: {"trial", "step", "time_s", "kind", "detail"}.
    safety_log: list[dict[str, Any]] = field(default_factory=list)
    # Other warnings logged while this trial ran (fp2.collected_warnings), each once.
    warnings: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["forces_tcp"] = None  # kept in the npz next to the JSON
        return d


@dataclass(frozen=True)
class MethodSummary:
    task: str
    method: str
    trials: int
    success_rate: float
    success_ci95: tuple[float, float]
    mean_score: float  # SR for SR tasks, CR for wipe_curve
    nfe: float  # mean over successful trials; NaN = N/A
    contact_phase_rate: float
    failures: dict[str, int]
    latency_ms: dict[str, float]
    safety_events: dict[str, int] = field(default_factory=dict)  # summed over trials, by kind
    trials_with_safety_events: int = 0

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["nfe"] = None if math.isnan(self.nfe) else self.nfe
        return d


def failure_columns(summaries: Iterable[MethodSummary]) -> tuple[str, ...]:
    """FP2's :data:`FAILURE_ORDER`, then any other category a task plugin's ``failure_category()`` gave."""
    own = sorted({k for s in summaries for k in s.failures} - set(FAILURE_ORDER))
    return (*FAILURE_ORDER, *own)


def summarize(
    results: Sequence[TrialResult],
    demo_forces: Sequence[np.ndarray] | None,
    *,
    sigma_floor_n: float = NFE_SIGMA_FLOOR_N,
) -> MethodSummary:
    """Aggregate one method's trials: SR with a 95 % Wilson interval, CR, NFE (successes only), failures."""
    if not results:
        raise ValueError("summarize: no trials")
    successes = [r.success for r in results]
    nfe = float("nan")
    if demo_forces is not None and len(demo_forces) >= 2 and any(successes):
        nfe = mean_nfe([r.forces_tcp for r in results], successes, demo_forces, sigma_floor_n=sigma_floor_n)
    failures = {k: 0 for k in FAILURE_ORDER}
    for r in results:
        if not r.success:
            failures[r.failure_category or "position_error"] = (
                failures.get(r.failure_category or "position_error", 0) + 1
            )
    latency: dict[str, list[float]] = {}
    for r in results:
        for k, v in r.latency_ms.items():
            latency.setdefault(k, []).append(v)
    n_ok = sum(successes)
    return MethodSummary(
        task=results[0].task,
        method=results[0].method,
        trials=len(results),
        success_rate=n_ok / len(results),
        success_ci95=wilson_interval(n_ok, len(results)),
        mean_score=float(np.mean([r.score for r in results])),
        nfe=nfe,
        contact_phase_rate=float(np.mean([r.reached_contact_phase for r in results])),
        failures=failures,
        latency_ms={k: float(np.median(v)) for k, v in latency.items()},
        safety_events=dict(sum((Counter(r.safety_events) for r in results), Counter())),
        trials_with_safety_events=sum(bool(r.safety_events) for r in results),
    )


def save_trials(path: str | Path, results: Sequence[TrialResult]) -> None:
    """``<path>.json`` (everything but the force traces) + ``<path>.npz`` (force traces by trial)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.with_suffix(".json").write_text(json.dumps([r.to_json() for r in results], indent=1) + "\n")
    np.savez_compressed(p.with_suffix(".npz"), **{f"trial_{r.trial}": r.forces_tcp for r in results})


def load_trials(path: str | Path) -> list[TrialResult]:
    p = Path(path)
    rows = json.loads(p.with_suffix(".json").read_text())
    forces = np.load(p.with_suffix(".npz"))
    out = []
    for row in rows:
        row["forces_tcp"] = forces[f"trial_{row['trial']}"]
        out.append(TrialResult(**row))
    return out

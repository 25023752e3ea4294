"""Write an evaluation's ``metrics.json`` and markdown summary."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from fp2.evaluation.records import MethodSummary, failure_columns


def _fmt(x: float, pct: bool = True) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "N/A"
    return f"{100 * x:.0f}%" if pct else f"{x:.2f}"


def write_metrics(
    out: Path, summaries: Mapping[str, MethodSummary], extra: Mapping[str, Any] | None = None
) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    payload = {"methods": {m: s.to_json() for m, s in summaries.items()}, **(extra or {})}
    path = out / "metrics.json"
    path.write_text(json.dumps(payload, indent=2) + "\n")
    return path


def summary_markdown(summaries: Mapping[str, MethodSummary], *, title: str, cr_task: bool = False) -> str:
    metric = "CR" if cr_task else "SR"
    lines = [
        f"# {title}",
        "",
        f"| method | trials | {metric} | SR (95% CI) | NFE ↓ | reached contact phase |",
        "|---|---|---|---|---|---|",
    ]
    for name, s in summaries.items():
        lo, hi = s.success_ci95
        lines.append(
            f"| {name} | {s.trials} | {_fmt(s.mean_score)} | {_fmt(s.success_rate)} ({_fmt(lo)}–{_fmt(hi)})"
            f" | {_fmt(s.nfe, pct=False)} | {_fmt(s.contact_phase_rate)} |"
        )
    columns = failure_columns(summaries.values())
    lines += [
        "",
        "Failure categories (count of failed trials):",
        "",
        "| method | " + " | ".join(columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for name, s in summaries.items():
        lines.append(f"| {name} | " + " | ".join(str(s.failures.get(k, 0)) for k in columns) + " |")
    keys = sorted({k for s in summaries.values() for k in s.latency_ms})
    if keys:
        lines += [
            "",
            "Median latency per component (ms):",
            "",
            "| method | " + " | ".join(keys) + " |",
            "|---|" + "---|" * len(keys),
        ]
        for name, s in summaries.items():
            lines.append(
                f"| {name} | " + " | ".join(f"{s.latency_ms.get(k, float('nan')):.3f}" for k in keys) + " |"
            )
    lines += ["", "Safety-layer events (per-trial records in trials_*.json, `safety_log`):", ""]
    for name, s in summaries.items():
        kinds = ", ".join(f"{k} × {n}" for k, n in sorted(s.safety_events.items())) or "none"
        lines.append(f"- {name}: {kinds} ({s.trials_with_safety_events} of {s.trials} trials)")
    return "\n".join(lines) + "\n"


def write_summary(
    out: Path, summaries: Mapping[str, MethodSummary], *, title: str, cr_task: bool = False
) -> Path:
    path = out / "summary.md"
    path.write_text(summary_markdown(summaries, title=title, cr_task=cr_task))
    return path

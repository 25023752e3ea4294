"""The plots a reader wants: force vs time over the demo band, failure stacked bars, per-task SR bars."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from fp2.evaluation.records import MethodSummary, TrialResult, failure_columns
from fp2.metrics import demo_force_band

_COLORS = {
    "success": "#4c956c",
    "position_error": "#8d99ae",
    "lost_contact": "#e07a5f",
    "insufficient_force": "#f2cc8f",
    "excess_force_jam": "#9d0208",
    "unstable_contact": "#6a4c93",
}


def pyplot():
    """matplotlib's pyplot on the headless Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_force_profiles(
    out: Path,
    demo_forces: Sequence[np.ndarray],
    trials: Mapping[str, Sequence[TrialResult]],
    *,
    title: str,
    grid: int = 200,
) -> Path:
    """Measured force norm vs normalised time: demo mean ± std band and one rollout per method (its
    first successful trial, else its first)."""
    traces = {}
    for method, results in trials.items():
        pick = next((r for r in results if r.success), results[0] if results else None)
        if pick is not None:
            traces[f"{method} ({'ok' if pick.success else 'fail'})"] = pick.forces_tcp
    return plot_force_traces(out, demo_forces, traces, title=title, grid=grid)


def plot_force_traces(
    out: str | Path,
    demo_forces: Sequence[np.ndarray],
    traces: Mapping[str, np.ndarray],
    *,
    title: str,
    grid: int = 200,
) -> Path:
    """Force norm vs normalised time τ ∈ [0, 1]: the demos' mean ± std band (``demo_forces``: per demo
    (T, 3) N) and one line per labelled rollout force ``(T, 3)`` N."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=120)
    draw_force_band(ax, force_norm_band(demo_forces, grid))
    for (label, forces), color in zip(
        traces.items(), ("#1d3557", "#e63946", "#2a9d8f", "#f4a261"), strict=False
    ):
        f = np.linalg.norm(np.asarray(forces), axis=1)
        ax.plot(np.linspace(0, 1, len(f)), f, color=color, lw=1.2, label=label)
    ax.set_xlabel("normalised time τ")
    ax.set_ylabel("|f| (N)")
    ax.set_title(title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return Path(out)


def force_norm_band(demo_forces: Sequence[np.ndarray], grid: int = 200) -> np.ndarray:
    """``(grid, 2)``: the demos' force-norm mean and std (N) on τ = linspace(0, 1, grid); ``demo_forces``
    per demo (T, 3) N."""
    norms = [np.linalg.norm(f, axis=1, keepdims=True).repeat(3, axis=1) for f in demo_forces]
    mean, std = demo_force_band(norms, grid)
    return np.stack([mean[:, 0], std[:, 0]], axis=1)


def draw_force_band(ax, band_n: np.ndarray) -> None:
    """The grey demos band (``band_n`` from :func:`force_norm_band`) on matplotlib axes ``ax``."""
    tau = np.linspace(0, 1, len(band_n))
    mean, std = band_n[:, 0], band_n[:, 1]
    ax.fill_between(tau, mean - std, mean + std, color="0.8", label="demos mean ± std")
    ax.plot(tau, mean, color="0.4", lw=1)


def plot_failure_bars(out: Path, summaries: Mapping[str, MethodSummary], *, title: str) -> Path:
    """Stacked bars per method: successes and each failure category (paper's failure analysis)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(1.4 * len(summaries) + 2.5, 3.2), dpi=120)
    names = list(summaries)
    bottom = np.zeros(len(names))
    for cat in ("success", *failure_columns(summaries.values())):
        vals = np.array(
            [
                round(s.success_rate * s.trials) if cat == "success" else s.failures.get(cat, 0)
                for s in summaries.values()
            ],
            dtype=float,
        )
        ax.bar(names, vals, bottom=bottom, color=_COLORS.get(cat), label=cat)  # a task's own: the next colour
        bottom += vals
    ax.set_ylabel("trials")
    ax.set_title(title)
    ax.legend(fontsize=7, bbox_to_anchor=(1.01, 1), loc="upper left")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_score_bars(
    out: Path, table: Mapping[str, Mapping[str, float]], *, ylabel: str = "SR / CR (%)"
) -> Path:
    """Grouped bars: task → method → score in [0, 1]."""
    plt = pyplot()
    tasks = list(table)
    methods = sorted({m for row in table.values() for m in row})
    width = 0.8 / max(len(methods), 1)
    fig, ax = plt.subplots(figsize=(1.6 * len(tasks) + 2, 3.2), dpi=120)
    x = np.arange(len(tasks))
    for i, m in enumerate(methods):
        ax.bar(x + i * width, [100 * table[t].get(m, np.nan) for t in tasks], width, label=m)
    ax.set_xticks(x + width * (len(methods) - 1) / 2, tasks, fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_ylim(0, 100)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out

"""Evaluation: metrics on recorded rollouts, the report writers, plots, and a 2-trial eval run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fp2.evaluation.plots import plot_failure_bars, plot_force_profiles, plot_score_bars
from fp2.evaluation.records import TrialResult, load_trials, save_trials, summarize
from fp2.evaluation.report import summary_markdown, write_metrics, write_summary


def _trial(i: int, success: bool, force: float, failure: str | None = None) -> TrialResult:
    return TrialResult(
        task="insert_peg",
        method="fp2",
        trial=i,
        seed=100 + i,
        success=success,
        score=float(success),
        failure_category=failure,
        reached_contact_phase=True,
        forces_tcp=np.tile([0.0, 0.0, force], (20, 1)),
        latency_ms={"pi": 0.2 + 0.1 * i},
    )


DEMOS = [np.tile([0.0, 0.0, 9.0], (30, 1)), np.tile([0.0, 0.0, 11.0], (25, 1))]


def test_safety_events_reach_the_trial_records_and_the_summary(tmp_path: Path) -> None:
    from dataclasses import replace

    event = {"trial": 1, "step": 40, "time_s": 0.8, "kind": "force_limit", "detail": "|F| 16 N > 15 N"}
    trials = [
        _trial(0, True, 10.0),
        replace(_trial(1, False, 20.0), safety_events={"force_limit": 2}, safety_log=[event, event]),
    ]
    s = summarize(trials, DEMOS)
    assert s.safety_events == {"force_limit": 2} and s.trials_with_safety_events == 1
    save_trials(tmp_path / "t", trials)
    assert load_trials(tmp_path / "t")[1].safety_log == [event, event]
    assert "force_limit × 2 (1 of 2 trials)" in summary_markdown({"fp2": s}, title="t")


def test_summary_counts_successes_failures_and_nfe_over_successes_only() -> None:
    trials = [_trial(0, True, 10.0), _trial(1, True, 15.0), _trial(2, False, 50.0, "excess_force_jam"),
              _trial(3, False, 0.0, None)]  # fmt: skip
    s = summarize(trials, DEMOS, sigma_floor_n=0.0)
    assert s.trials == 4 and s.success_rate == 0.5 and s.mean_score == 0.5
    sigma = math.sqrt(2.0)
    expected = np.mean([0.0, math.sqrt(((5.0 - sigma) / (sigma + 1e-8)) ** 2 / 3)])
    assert s.nfe == pytest.approx(expected)
    assert s.failures["excess_force_jam"] == 1 and s.failures["position_error"] == 1
    assert s.latency_ms["pi"] == pytest.approx(0.35)
    assert s.success_ci95[0] < 0.5 < s.success_ci95[1]
    none_ok = summarize([_trial(0, False, 1.0, "lost_contact")], DEMOS)
    assert math.isnan(none_ok.nfe) and none_ok.to_json()["nfe"] is None


def test_trials_round_trip_and_reports(tmp_path: Path) -> None:
    trials = [_trial(0, True, 10.0), _trial(1, False, 30.0, "lost_contact")]
    save_trials(tmp_path / "trials", trials)
    again = load_trials(tmp_path / "trials")
    assert [t.success for t in again] == [True, False]
    np.testing.assert_array_equal(again[1].forces_tcp, trials[1].forces_tcp)
    summaries = {
        "fp2": summarize(trials, DEMOS),
        "foundation": summarize([_trial(0, False, 0.0, "lost_contact")], DEMOS),
    }
    metrics = json.loads(write_metrics(tmp_path, summaries, extra={"task": "insert_peg"}).read_text())
    assert (
        metrics["methods"]["fp2"]["success_rate"] == 0.5 and metrics["methods"]["foundation"]["nfe"] is None
    )
    md = write_summary(tmp_path, summaries, title="peg").read_text()
    assert "| fp2 | 2 | 50% |" in md and "| foundation | 1 | 0% |" in md and "N/A" in md
    assert "lost_contact" in summary_markdown(summaries, title="t")
    for path in (
        plot_force_profiles(tmp_path / "f.png", DEMOS, {"fp2": trials}, title="peg"),
        plot_failure_bars(tmp_path / "b.png", summaries, title="peg"),
        plot_score_bars(tmp_path / "s.png", {"insert_peg": {"fp2": 0.5, "foundation": 0.0}}),
    ):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_task_plugins_own_failure_category_gets_a_column_and_a_bar(tmp_path: Path) -> None:
    """A task plugin's ``failure_category()`` may name a category FP2 does not know; it is counted, shown
    after FP2's own columns and drawn in the failure bars."""
    s = summarize([_trial(0, False, 0.0, "table_missed"), _trial(1, False, 0.0, "lost_contact")], DEMOS)
    assert s.failures["table_missed"] == 1 and s.failures["lost_contact"] == 1
    header = next(
        line for line in summary_markdown({"fp2": s}, title="t").splitlines() if "table_missed" in line
    )
    assert header.endswith("| unstable_contact | table_missed |")
    assert plot_failure_bars(tmp_path / "b.png", {"fp2": s}, title="t").read_bytes()[:4] == b"\x89PNG"


def test_two_trial_eval_run_end_to_end(
    tiny_peg_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture[str]
) -> None:
    """A tiny run directory (2 demos, a few optimiser steps per stage) evaluated for 2 trials per method;
    a warning logged while the stack loads lands in the summary and the trial records, not on stderr."""
    import logging

    import fp2.evaluation.run_eval as run_eval
    from fp2.evaluation.run_eval import EvalSpec, evaluate
    from fp2.evaluation.run_layout import load_run

    run = tiny_peg_run
    load_stack = run_eval._load_stack

    def warning_stack(spec: EvalSpec):
        logging.getLogger("fp2_adapters.test").warning("backend %s: weights look odd", "toy")
        return load_stack(spec)

    monkeypatch.setattr(run_eval, "_load_stack", warning_stack)
    capfd.readouterr()
    for method in ("foundation", "fp2"):
        spec = EvalSpec("insert_peg", load_run(run), method, image_size=16, overrides=("episode_steps=60",))
        summary = evaluate(spec, 2, 100_000, tmp_path / method, workers=1)
        assert summary["trials"] == 2 and 0.0 <= summary["success_rate"] <= 1.0
        metrics = json.loads((tmp_path / method / "metrics.json").read_text())
        assert metrics["trials"] == 2
        warning = "fp2_adapters.test: backend toy: weights look odd"
        assert summary["warnings"] == metrics["warnings"] and warning in summary["warnings"]
        assert "weights look odd" not in capfd.readouterr().err
        assert warning in (tmp_path / method / "summary.md").read_text()
        assert (tmp_path / method / "summary.md").is_file()
        trials = load_trials(next((tmp_path / method).glob("trials_*.json")))
        assert [t.seed for t in trials] == [100_000, 100_001]
        assert all(t.steps > 0 and t.forces_tcp.shape == (t.steps, 3) for t in trials)
        assert all(e["trial"] == t.trial for t in trials for e in t.safety_log)
        assert all(warning in t.warnings for t in trials)
        if method == "fp2":
            assert "pi" in trials[0].latency_ms
    # what the evals wrote is enough for `fp2 report` (Table I rows of the two methods)
    from fp2.evaluation.tables import build_tables

    rows = json.loads(build_tables([tmp_path / "foundation", tmp_path / "fp2"], ["1"])["table1.json"])["rows"]
    assert [(r["backend"], r["task"], r["method"], r["trials"], r["seed"]) for r in rows] == [
        ("toy", "insert_peg", m, 2, 100_000) for m in ("foundation", "fp2")
    ]

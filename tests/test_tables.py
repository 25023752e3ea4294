"""``fp2 report``: Table I / Table II rows from evaluation directories (synthetic evals, written by the
same writers ``fp2 eval`` uses), and what ``fp2 eval`` records for it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fp2.evaluation.records import TrialResult, summarize
from fp2.evaluation.report import write_metrics
from fp2.evaluation.run_eval import EvalSpec, eval_record
from fp2.evaluation.run_layout import RunLayout
from fp2.evaluation.tables import ReportError, build_tables, write_tables
from fp2.metrics import wilson_interval
from fp2.output_dir import OutputError
from fp2.training.rfm_stages import ADAPTED_FILE, ADAPTED_TYPE

TABLE1_KEYS = {"backend", "task", "method", "trials", "seed", "success_rate", "ci95", "nfe",
               "contact_phase_rate", "failures"}  # fmt: skip
TABLE2_KEYS = {"variant", "object", "trials", "seed", "success_rate", "ci95", "latency_ms"}


def _adapted(tmp: Path, name: str, *, reads_wrench: bool | None) -> Path:
    d = tmp / "runs" / name
    d.mkdir(parents=True)
    header = {"type": ADAPTED_TYPE, "backend": "toy", "mode": "full"}
    if reads_wrench is not None:
        header["reads_wrench"] = reads_wrench
    (d / ADAPTED_FILE).write_text(json.dumps(header))
    return d


def _eval(
    root: Path,
    name: str,
    *,
    task: str = "flip_box",
    method: str = "fp2",
    policy: str | None = "fp2",
    variant: str | None = None,
    reads_wrench: bool | None = False,
    scores: tuple[float, ...] = (1.0, 1.0, 0.0, 1.0, 0.0),
    pi_ms: float = 0.3,
) -> Path:
    """An eval directory as `fp2 eval` writes it: metrics.json of summarize() + eval_record()."""
    adapted = _adapted(root, name, reads_wrench=reads_wrench)
    spec = EvalSpec(task, RunLayout(adapted=str(adapted)), method, policy_variant=policy, variant=variant)
    trials = [
        TrialResult(
            task=task,
            method=method,
            trial=i,
            seed=7 + i,
            success=s == 1.0,
            score=s,
            failure_category=None if s == 1.0 else "lost_contact",
            reached_contact_phase=i > 0,
            forces_tcp=np.zeros((4, 3)),
            latency_ms={"pi": pi_ms, "rfm": 5.0},
        )
        for i, s in enumerate(scores)
    ]
    out = root / "evals" / name
    write_metrics(out, {method: summarize(trials, None)}, extra={**eval_record(spec, len(scores), 7)})
    return out


def _table1_evals(root: Path, task: str = "insert_peg") -> list[Path]:
    return [
        _eval(root, f"{task}_fp2", task=task),
        _eval(
            root, f"{task}_found", task=task, method="foundation", policy=None, scores=(1.0, 0.0, 0.0, 0.0)
        ),
        _eval(root, f"{task}_rfm", task=task, method="foundation", policy=None, reads_wrench=True),
        _eval(root, f"{task}_fpl", task=task, method="regen", policy="fp2_wrist+regen"),
    ]


def test_eval_record_names_what_ran(tmp_path: Path) -> None:
    adapted = _adapted(tmp_path, "a", reads_wrench=True)
    spec = EvalSpec("wipe_curve", RunLayout(adapted=str(adapted)), "foundation", policy_variant="fp2")
    rec = eval_record(spec, 3, 11)
    assert rec == {"task": "wipe_curve", "score": "CR", "seed": 11, "trials": 3, "variant": None,
                   "eval_method": "foundation", "policy_variant": None, "backend": "toy",
                   "rfm_reads_wrench": True}  # fmt: skip


def test_toy_backend_info_says_whether_it_reads_the_wrench() -> None:
    from fp2_adapters.toy.backend import ToyBackend

    assert ToyBackend.create(tiny=True, wrench_token=True).info.reads_wrench
    assert not ToyBackend.create(tiny=True).info.reads_wrench


def test_table1_rows_follow_the_schema_with_the_method_told_by_what_ran(tmp_path: Path) -> None:
    files = build_tables(_table1_evals(tmp_path) + _table1_evals(tmp_path, "flip_box"), ["1"])
    rows = json.loads(files["table1.json"])["rows"]
    assert set(json.loads(files["table1.json"])) == {"rows"}
    assert all(set(r) == TABLE1_KEYS for r in rows)
    methods = ("foundation", "fp2", "force_aware_rfm", "force_policy_like")
    assert [(r["task"], r["method"]) for r in rows] == [
        (t, m) for t in ("flip_box", "insert_peg") for m in methods
    ]
    fp2 = rows[1]
    assert fp2["backend"] == "toy" and fp2["trials"] == 5 and fp2["seed"] == 7
    assert fp2["success_rate"] == pytest.approx(0.6)
    assert fp2["ci95"] == pytest.approx(list(wilson_interval(3, 5)))
    assert fp2["ci95"] == pytest.approx([0.2307, 0.8824], abs=1e-4)  # the Wilson interval of 3 / 5
    assert fp2["nfe"] is None  # no demos: N/A
    assert fp2["contact_phase_rate"] == pytest.approx(0.8)
    assert fp2["failures"]["lost_contact"] == 2
    assert rows[0]["success_rate"] == pytest.approx(0.25)
    assert (
        "| toy | flip_box | fp2 | 5 | SR 60% (23%–88%) | N/A | 80% | lost_contact 2 |" in files["table1.md"]
    )


def test_wipe_curve_rows_hold_cr_with_a_wilson_interval_on_pseudo_successes(tmp_path: Path) -> None:
    ev = _eval(tmp_path, "wipe", task="wipe_curve", scores=(1.0, 0.5, 0.25, 0.0))
    row = json.loads(build_tables([ev], ["1"])["table1.json"])["rows"][0]
    assert row["success_rate"] == pytest.approx(0.4375)  # CR, not SR (1 / 4)
    assert row["ci95"] == pytest.approx(list(wilson_interval(1.75, 4)))
    assert "CR 44%" in build_tables([ev], ["1"])["table1.md"]


def test_table2_rows_per_variant_and_object_with_pi_latency(tmp_path: Path) -> None:
    evals = [
        _eval(tmp_path, "z_color", policy="z_only", variant="color"),
        _eval(tmp_path, "fp2_seen", pi_ms=0.25),
        _eval(tmp_path, "z_seen", policy="z_only"),
        _eval(tmp_path, "regen_seen", method="regen", policy="fp2+regen", pi_ms=1.5),
    ]
    rows = json.loads(build_tables(evals, ["2"])["table2.json"])["rows"]
    assert all(set(r) == TABLE2_KEYS for r in rows)
    assert [(r["variant"], r["object"]) for r in rows] == [
        ("fp2", "seen"), ("z_only", "seen"), ("z_only", "color"), ("fp2+regen", "seen")
    ]  # fmt: skip
    assert rows[0]["latency_ms"] == pytest.approx(0.25) and rows[3]["latency_ms"] == pytest.approx(1.5)


def test_report_refuses_to_overwrite_a_table_unless_told(tmp_path: Path) -> None:
    evals = _table1_evals(tmp_path)
    out = tmp_path / "results"
    written = write_tables(out, evals, ["1"])
    assert sorted(p.name for p in written) == ["table1.json", "table1.md"]
    before = (out / "table1.json").read_text()
    with pytest.raises(OutputError, match="already exists; pass --overwrite"):
        write_tables(out, evals[:2], ["1"])
    assert (out / "table1.json").read_text() == before
    write_tables(out, evals[:2], ["1"], overwrite=True)
    assert len(json.loads((out / "table1.json").read_text())["rows"]) == 2
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporaries left


@pytest.mark.parametrize(
    ("make", "which", "message"),
    [
        (lambda t: [t / "nothing"], "1", "not a directory"),
        (lambda t: [_eval(t, "zo", policy="z_only")], "1", "not a Table I method"),
        (lambda t: [_eval(t, "col", variant="color")], "1", "Table I is on the seen objects"),
        (lambda t: [_eval(t, "a"), _eval(t, "b")], "1", "a second eval of"),
        (lambda t: [_eval(t, "old", method="foundation", policy=None, reads_wrench=None)], "1", "re-run"),
        (lambda t: [_eval(t, "rg", policy="fp2+regen")], "2", "--regen"),
        (lambda t: [_eval(t, "f", method="foundation", policy=None)], "2", "foundation alone"),
        (lambda t: [_eval(t, "p"), _eval(t, "w", task="wipe_curve")], "2", "one task's"),
        (lambda t: [_eval(t, "x")], "3", "expected 1 and/or 2"),
    ],
)
def test_report_names_the_bad_input(tmp_path: Path, make, which: str, message: str) -> None:
    with pytest.raises(ReportError, match=message):
        build_tables(make(tmp_path), [which])


def test_report_rejects_an_eval_written_before_the_record(tmp_path: Path) -> None:
    ev = _eval(tmp_path, "old")
    metrics = json.loads((ev / "metrics.json").read_text())
    del metrics["eval_method"], metrics["backend"]
    (ev / "metrics.json").write_text(json.dumps(metrics))
    with pytest.raises(ReportError, match=r"lacks \['eval_method', 'backend'\].*re-run the eval"):
        build_tables([ev], ["1"])
    (ev / "metrics.json").write_text("{not json")
    with pytest.raises(ReportError, match="unreadable JSON"):
        build_tables([ev], ["1"])


def test_fp2_report_command_writes_both_tables_and_fails_in_one_line(tmp_path: Path, capsys) -> None:
    from fp2.cli.app import main

    evals = [str(p) for p in _table1_evals(tmp_path, "flip_box")]
    out = tmp_path / "results"
    with pytest.raises(SystemExit) as done:
        main(["report", "--which", "1", "--out", str(out), *evals])
    assert done.value.code == 0 and (out / "table1.json").is_file() and (out / "table1.md").is_file()
    capsys.readouterr()
    with pytest.raises(SystemExit) as done:
        main(["report", "--which", "1", "--out", str(out), *evals])
    err = capsys.readouterr().err.strip().splitlines()
    assert done.value.code == 1 and len(err) == 1 and "pass --overwrite" in err[0]


def test_force_aware_rfm_runs_through_pretrain_adapt_and_eval(tiny_peg_run: Path, tmp_path: Path) -> None:
    """The Table I baseline: a toy RFM with ``wrench_token`` (stage 0) adapted in stage 1, evaluated
    alone; the eval feeds it the measured wrench (the toy raises on a batch without one), and
    ``fp2 report`` names the row ``force_aware_rfm``."""
    from fp2.bench.timing import single_thread
    from fp2.config import config_to_dict
    from fp2.evaluation.run_eval import evaluate
    from fp2.training.loop import TrainConfig
    from fp2.training.rfm_stages import AdaptConfig, adapt_backend, pretrain_toy
    from fp2_adapters.toy.config import tiny_config

    demos = [tiny_peg_run / "demos"]
    few = TrainConfig(steps=2, batch_size=4)
    with single_thread():
        toy = {**config_to_dict(tiny_config()), "wrench_token": True}
        pretrain_toy(demos, tmp_path / "s0", config=few, toy_overrides=toy, show_progress=False)
        adapt = AdaptConfig(lora_rank=2, train=few)
        adapt_backend("toy", tmp_path / "s0", demos, tmp_path / "s1", config=adapt, show_progress=False)
    run = RunLayout(adapted=str(tmp_path / "s1"), datasets=tuple(map(str, demos)))
    spec = EvalSpec("insert_peg", run, "foundation", image_size=16, overrides=("episode_steps=40",))
    evaluate(spec, 1, 100_000, tmp_path / "eval", workers=1)
    row = json.loads(build_tables([tmp_path / "eval"], ["1"])["table1.json"])["rows"][0]
    assert (row["backend"], row["method"], row["trials"]) == ("toy", "force_aware_rfm", 1)


# --- scripts/tables.sh: the commands it runs, and its refusals (the tiny run itself takes minutes) -----

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "tables.sh"


def _script(*args: str):
    import subprocess

    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, timeout=120)


def test_tables_script_lists_the_commands_of_each_table(tmp_path: Path) -> None:
    from fp2.force_policy.config import FORCE_POLICY_VARIANTS
    from fp2_plugins.mujoco.tasks import task_variants

    one = _script("--which", "1", "--out", str(tmp_path / "t"), "--dry-run")
    assert one.returncode == 0, one.stderr
    evals = [line for line in one.stderr.splitlines() if " eval " in line]
    assert len(evals) == 4 * (2 * 3 + 1)  # 4 tasks × (toy, oracle) × 3 methods + the toy's force-aware RFM
    aware = [e for e in evals if "force_aware_rfm" in e]
    assert len(aware) == 4 and all("--no-fp2" in e and "s1_wrench" in e for e in aware)
    assert sum("--set wrench_token=true" in line for line in one.stderr.splitlines()) == 1
    assert all("--regen" in e and "fp2_wrist+regen" in e for e in evals if "force_policy_like" in e)
    assert all("--trials 25" in e for e in evals)
    assert one.stderr.splitlines()[-1].split()[2:4] == ["report", "--which"]
    two = _script("--which", "2", "--quick", "--out", str(tmp_path / "t"), "--dry-run")
    evals = [line for line in two.stderr.splitlines() if " eval " in line]
    assert len(evals) == len(FORCE_POLICY_VARIANTS) * (1 + len(task_variants("flip_box")))
    assert all(("--regen" in e) == ("+regen" in e) for e in evals)  # a +regen π_F drives the motion
    assert sum("--variant color" in e for e in evals) == len(FORCE_POLICY_VARIANTS)
    assert not (tmp_path / "t").exists()  # a dry run writes nothing


def test_tables_script_refuses_bad_arguments_and_an_existing_table(tmp_path: Path) -> None:
    bad = _script("--which", "3", "--out", str(tmp_path))
    assert bad.returncode == 2 and "--which: expected 1 or 2" in bad.stderr
    assert "--out DIR is required" in _script("--which", "1").stderr
    (tmp_path / "table2.json").write_text("{}")
    kept = _script("--which", "2", "--out", str(tmp_path), "--dry-run")
    assert kept.returncode == 2 and "already exists; pass --overwrite" in kept.stderr
    assert _script("--which", "2", "--out", str(tmp_path), "--dry-run", "--overwrite").returncode == 0

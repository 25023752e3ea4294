"""``fp2 report``: the paper's Table I and Table II analogues from ``fp2 eval`` output directories.

Every field of a row is read from what the eval wrote to its ``metrics.json`` (the summary of its one
method, and the record of what ran: :func:`fp2.evaluation.run_eval.eval_record`); nothing is typed in.

- **Table I** (``table1.json``): one row per (backend, task, method) on the seen objects. The method is
  told by what ran: ``foundation`` = ``fp2 eval --no-fp2`` on an RFM that does not read the wrench,
  ``force_aware_rfm`` = the same on one that does (the toy with ``wrench_token``), ``fp2`` = π_F
  variant ``fp2``, ``force_policy_like`` = ``fp2 eval --regen`` with π_F ``fp2_wrist+regen``.
- **Table II** (``table2.json``): one row per (π_F variant, object) of one task, ``object`` = ``seen``
  or the held-out variant's name; ``+regen`` variants count only when evaluated with ``--regen`` (their
  re-generated actions drive the motion), ``latency_ms`` is π_F's median per-inference wall time.

``success_rate`` is the mean trial score: SR, or CR for a completion-scored task (wipe_curve). ``ci95`` is
the 95 % Wilson interval of it; for CR it is taken on n·CR pseudo-successes, which is conservative
because a score in [0, 1] with mean p has variance at most p (1 − p), the Bernoulli variance.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fp2.errors import FP2Error
from fp2.force_policy.config import FORCE_POLICY_VARIANTS, REGEN_SUFFIX
from fp2.metrics import wilson_interval

TABLE1_METHODS = ("foundation", "fp2", "force_aware_rfm", "force_policy_like")
FORCE_POLICY_LIKE_VARIANT = "fp2_wrist" + REGEN_SUFFIX
SEEN = "seen"
TABLE_FILES = {"1": "table1", "2": "table2"}
_RECORD_KEYS = ("task", "score", "seed", "trials", "variant", "eval_method", "policy_variant", "backend")
_SUMMARY_KEYS = ("trials", "mean_score", "success_ci95", "nfe", "contact_phase_rate", "failures")


class ReportError(FP2Error, ValueError):
    """An evaluation directory ``fp2 report`` cannot turn into a table row."""


@dataclass(frozen=True)
class EvalResult:
    """One ``fp2 eval`` output: what ran (``record``) and its method's summary (``summary``)."""

    where: str
    record: dict[str, Any]
    summary: dict[str, Any]

    @property
    def success_rate(self) -> float:
        return float(self.summary["mean_score"])

    @property
    def ci95(self) -> list[float]:
        if self.record["score"] == "CR":
            trials = int(self.summary["trials"])
            return list(wilson_interval(self.success_rate * trials, trials))
        return [float(x) for x in self.summary["success_ci95"]]


def load_eval(directory: str | Path) -> EvalResult:
    """Read ``directory/metrics.json`` as ``fp2 eval`` (or ``fp2 pipeline``'s eval/<method>) wrote it."""
    d = Path(directory)
    path = d / "metrics.json"
    if not d.is_dir():
        raise ReportError(f"{d}: not a directory; expected an `fp2 eval --out` directory")
    try:
        payload = json.loads(path.read_text())
    except FileNotFoundError:
        raise ReportError(f"{d}: has no metrics.json; expected an `fp2 eval --out` directory") from None
    except (OSError, json.JSONDecodeError) as e:
        raise ReportError(f"{path}: unreadable JSON ({e})") from None
    methods = payload.get("methods") if isinstance(payload, dict) else None
    if not isinstance(methods, dict) or len(methods) != 1:
        raise ReportError(f"{path}: expected 'methods' with one evaluated method, as `fp2 eval` writes")
    missing = [k for k in _RECORD_KEYS if k not in payload]
    if missing:
        raise ReportError(
            f"{path}: lacks {missing} (written by an older `fp2 eval`); re-run the eval to record them"
        )
    summary = next(iter(methods.values()))
    missing = [k for k in _SUMMARY_KEYS if not isinstance(summary, dict) or k not in summary]
    if missing:
        raise ReportError(f"{path}: the method summary lacks {missing}")
    return EvalResult(str(d), {k: payload[k] for k in (*_RECORD_KEYS, "rfm_reads_wrench") if k in payload},
                      summary)  # fmt: skip


def table1_method(ev: EvalResult) -> str:
    """Which Table I method ``ev`` is, from what ran; raises for an eval that is none of them."""
    r = ev.record
    method, variant = r["eval_method"], r["policy_variant"]
    if r["variant"] is not None:
        raise ReportError(
            f"{ev.where}: ran on held-out variant {r['variant']!r}; Table I is on the seen objects"
        )
    if method == "foundation":
        reads = r.get("rfm_reads_wrench")
        if reads is None:
            raise ReportError(
                f"{ev.where}: its stage-1 output does not record whether the RFM reads the wrench "
                "(written before fp2 recorded it); re-run `fp2 adapt` and the eval"
            )
        return "force_aware_rfm" if reads else "foundation"
    if method == "fp2" and variant == "fp2" and not r.get("rfm_reads_wrench"):
        return "fp2"
    if method == "regen" and variant == FORCE_POLICY_LIKE_VARIANT:
        return "force_policy_like"
    raise ReportError(
        f"{ev.where}: eval method {method!r} with π_F {variant!r} is not a Table I method; expected "
        f"--no-fp2, π_F 'fp2', or --regen with π_F {FORCE_POLICY_LIKE_VARIANT!r}"
    )


def _nan_to_none(x: Any) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


def table1_rows(evals: Sequence[EvalResult]) -> list[dict[str, Any]]:
    rows: dict[tuple[str, str, str], tuple[str, dict[str, Any]]] = {}
    for ev in evals:
        r, s = ev.record, ev.summary
        method = table1_method(ev)
        key = (r["backend"], r["task"], method)
        if key in rows:
            raise ReportError(f"{ev.where}: a second eval of {key} (the first: {rows[key][0]})")
        rows[key] = (ev.where, {
            "backend": r["backend"], "task": r["task"], "method": method, "trials": int(s["trials"]),
            "seed": int(r["seed"]), "success_rate": ev.success_rate, "ci95": ev.ci95,
            "nfe": _nan_to_none(s["nfe"]), "contact_phase_rate": float(s["contact_phase_rate"]),
            "failures": {k: int(v) for k, v in s["failures"].items()},
        })  # fmt: skip
    order = {m: i for i, m in enumerate(TABLE1_METHODS)}
    return [row for _, (_, row) in sorted(rows.items(), key=lambda kv: (kv[0][0], kv[0][1], order[kv[0][2]]))]


def table2_rows(evals: Sequence[EvalResult]) -> list[dict[str, Any]]:
    rows: dict[tuple[str, str], tuple[str, dict[str, Any]]] = {}
    tasks = {ev.record["task"]: ev.where for ev in evals}
    if len(tasks) > 1:
        raise ReportError(f"Table II is one task's; the evals hold several: {sorted(tasks.items())}")
    for ev in evals:
        r, s = ev.record, ev.summary
        variant = r["policy_variant"]
        if r["eval_method"] == "foundation" or variant is None:
            raise ReportError(
                f"{ev.where}: ran the foundation alone (--no-fp2); Table II rows are π_F variants"
            )
        if variant not in FORCE_POLICY_VARIANTS:
            raise ReportError(
                f"{ev.where}: π_F variant {variant!r} is not one of {sorted(FORCE_POLICY_VARIANTS)}"
            )
        if variant.endswith(REGEN_SUFFIX) != (r["eval_method"] == "regen"):
            raise ReportError(
                f"{ev.where}: π_F {variant!r} evaluated with method {r['eval_method']!r}; Table II evaluates "
                f"the {REGEN_SUFFIX} variants with `fp2 eval --regen` and the others without"
            )
        obj = r["variant"] or SEEN
        if (variant, obj) in rows:
            raise ReportError(
                f"{ev.where}: a second eval of {variant} on {obj} (the first: {rows[variant, obj][0]})"
            )
        latency = s.get("latency_ms", {}).get("pi")
        rows[variant, obj] = (ev.where, {
            "variant": variant, "object": obj, "trials": int(s["trials"]), "seed": int(r["seed"]),
            "success_rate": ev.success_rate, "ci95": ev.ci95, "latency_ms": _nan_to_none(latency),
        })  # fmt: skip
    order = {v: i for i, v in enumerate(FORCE_POLICY_VARIANTS)}
    return [
        row
        for _, (_, row) in sorted(rows.items(), key=lambda kv: (order[kv[0][0]], kv[0][1] != SEEN, kv[0][1]))
    ]


def _pct(x: float | None) -> str:
    return "N/A" if x is None else f"{100 * x:.0f}%"


def _num(x: float | None, digits: int = 2) -> str:
    return "N/A" if x is None else f"{x:.{digits}f}"


def table1_markdown(rows: Sequence[dict[str, Any]], scores: dict[str, str]) -> str:
    lines = [
        "| backend | task | method | trials | SR / CR (95% CI) | NFE ↓ | reached contact phase | failures |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lo, hi = r["ci95"]
        fails = ", ".join(f"{k} {n}" for k, n in r["failures"].items() if n) or "none"
        lines.append(
            f"| {r['backend']} | {r['task']} | {r['method']} | {r['trials']} | {scores[r['task']]} "
            f"{_pct(r['success_rate'])} ({_pct(lo)}–{_pct(hi)}) | {_num(r['nfe'])} | "
            f"{_pct(r['contact_phase_rate'])} | {fails} |"
        )
    return "\n".join(lines) + "\n"


def table2_markdown(rows: Sequence[dict[str, Any]], score: str) -> str:
    lines = [
        f"| π_F variant | object | trials | {score} (95% CI) | π_F latency (ms, median) |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lo, hi = r["ci95"]
        lines.append(
            f"| {r['variant']} | {r['object']} | {r['trials']} | {_pct(r['success_rate'])} "
            f"({_pct(lo)}–{_pct(hi)}) | {_num(r['latency_ms'], 3)} |"
        )
    return "\n".join(lines) + "\n"


def build_tables(eval_dirs: Sequence[str | Path], which: Sequence[str]) -> dict[str, str]:
    """``{file name: text}`` of ``tableN.json`` and ``tableN.md`` for each N in ``which`` ("1", "2")."""
    bad = sorted(set(which) - set(TABLE_FILES))
    if bad or not which:
        raise ReportError(f"--which {bad or which}: expected 1 and/or 2")
    if not eval_dirs:
        raise ReportError("no evaluation directories given; expected `fp2 eval --out` directories")
    evals = [load_eval(d) for d in eval_dirs]
    scores = {ev.record["task"]: ev.record["score"] for ev in evals}
    files: dict[str, str] = {}
    for n in sorted(set(which)):
        rows = table1_rows(evals) if n == "1" else table2_rows(evals)
        md = table1_markdown(rows, scores) if n == "1" else table2_markdown(rows, next(iter(scores.values())))
        sources = "".join(f"- {ev.where}\n" for ev in evals)
        files[f"{TABLE_FILES[n]}.json"] = json.dumps({"rows": rows}, indent=2) + "\n"
        files[f"{TABLE_FILES[n]}.md"] = md + f"\nWritten by `fp2 report` from:\n\n{sources}"
    return files


def write_tables(
    out: str | Path, eval_dirs: Sequence[str | Path], which: Sequence[str], *, overwrite: bool = False
) -> list[Path]:
    """Build the tables and write them into ``out`` (created if needed), all or none; an existing table
    file is replaced only with ``overwrite``."""
    from fp2.atomic_io import atomic_write_texts
    from fp2.output_dir import OutputError, check_output_file

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: is a file; expected a directory for the tables")
    files = build_tables(eval_dirs, which)
    paths = {out / name: text for name, text in files.items()}
    for path in paths:
        check_output_file(path, suffix=path.suffix, overwrite=overwrite)
    atomic_write_texts(paths)
    return list(paths)

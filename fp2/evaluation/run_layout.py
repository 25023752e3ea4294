"""Where a trained run's artefacts lie: the stage-1 adapted backend, the stage-2 ψ, the stage-3 π_F(s)
and the demos whose force band NFE is measured against.

A run is found from whatever the user has:

- a directory with ``run.json`` (what ``fp2 pipeline`` writes; keys in :data:`RUN_KEYS`, paths relative
  to that directory or absolute);
- any directory that holds the three stage outputs in sub-directories (up to two levels down, whatever
  wrote them): ``fp2_adapted.json`` marks stage 1, ``compressor/`` + ``report.json`` stage 2,
  ``fp2_stage3.json`` stage 3 (keyed by the π_F variant it records);
- the stage outputs named one by one (``--adapted``, ``--compressor``, ``--force-policy``). A missing
  upstream stage is taken from what the downstream one recorded: π_F's ``fp2_stage3.json`` names its ψ,
  ψ's ``report.json`` names its adapted backend. The demos default to the datasets π_F (else ψ, else
  stage 1) was trained on.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fp2.checkpoint import CheckpointError, read_json_object
from fp2.training.force_policy_stage import STAGE3_FILE
from fp2.training.rfm_stages import ADAPTED_FILE

RUN_FILE = "run.json"
RUN_KEYS: dict[str, str] = {
    "adapted": "stage-1 output directory (holds fp2_adapted.json)",
    "compressor": "stage-2 output directory (holds compressor/ and report.json)",
    "force_policies": "{variant: stage-3 output directory (holds fp2_stage3.json)}",
    "demos": "{task: LeRobotDataset directory}: the demos of the NFE force band",
}
"""The keys ``fp2 eval`` reads from ``run.json`` (``fp2 pipeline`` also writes ``task``, ``backend``,
``config``: informational)."""

_SCAN_DEPTH = 2  # run/s3_force_policy/fp2 is two levels below the run


@dataclass(frozen=True)
class RunLayout:
    """A trained run's artefacts (absolute paths). ``compressor`` / ``force_policies`` are empty for a
    run that only has stage 1 (enough for the foundation-policy-alone baseline)."""

    adapted: str
    compressor: str | None = None
    force_policies: Mapping[str, str] = field(default_factory=dict)
    task_demos: Mapping[str, tuple[str, ...]] = field(default_factory=dict)  # run.json: per task
    datasets: tuple[str, ...] = ()  # what the stages were trained on (any task)
    where: str = "run"  # how the run was named, for error messages

    def demos_for(self, task: str) -> tuple[str, ...]:
        """The demo datasets of ``task`` (the NFE band): run.json's entry, else the training datasets."""
        if task in self.task_demos:
            return self.task_demos[task]
        if self.task_demos or not self.datasets:
            raise CheckpointError(
                f"{self.where}: has no demos of task {task!r} (has {sorted(self.task_demos)}); "
                "pass --demos DATASET"
            )
        return self.datasets

    def force_policy(self, variant: str | None) -> tuple[str, str]:
        """``(variant, directory)`` of a trained π_F; ``None`` picks ``fp2``, else the only one."""
        policies = dict(self.force_policies)
        if not policies:
            raise CheckpointError(f"{self.where}: has no trained force policy (stage 3); pass --force-policy")
        if variant is None:
            if "fp2" in policies or len(policies) == 1:
                variant = "fp2" if "fp2" in policies else next(iter(policies))
            else:
                raise CheckpointError(
                    f"{self.where}: holds several force policies {sorted(policies)}; pick one with "
                    "--policy-variant"
                )
        if variant not in policies:
            raise CheckpointError(f"--policy-variant {variant}: not in {self.where} (has {sorted(policies)})")
        return variant, policies[variant]

    def require_compressor(self) -> str:
        if self.compressor is None:
            raise CheckpointError(f"{self.where}: has no trained compressor (stage 2); pass --compressor")
        return self.compressor

    def paths(self) -> list[str]:
        """Every artefact and dataset the run reads (for ``--out`` checks)."""
        demos = [p for ds in self.task_demos.values() for p in ds]
        own = [self.adapted, self.compressor, *self.force_policies.values(), *demos, *self.datasets]
        return [p for p in own if p is not None]


def read_run(run: str | os.PathLike[str]) -> dict[str, Any]:
    """``run.json`` of ``run``, with the keys eval needs (a clear error naming the missing ones)."""
    info = read_json_object(Path(run) / RUN_FILE, where=f"--run {run}")
    missing = [k for k in RUN_KEYS if k not in info]
    if missing:
        raise CheckpointError(f"--run {run}: {RUN_FILE} lacks {missing}")
    return info


def load_run(
    run: str | os.PathLike[str] | None = None,
    *,
    adapted: str | os.PathLike[str] | None = None,
    compressor: str | os.PathLike[str] | None = None,
    force_policy: str | os.PathLike[str] | None = None,
    demos: Sequence[str | os.PathLike[str]] = (),
) -> RunLayout:
    """Find a run's artefacts (see the module docstring); explicit stage outputs win over ``run``'s."""
    found: dict[str, Any] = {"force_policies": {}, "task_demos": {}}
    where = "run"
    if run is not None:
        root = Path(run)
        where = f"--run {run}"
        if not root.is_dir():
            raise CheckpointError(f"{where}: not a directory")
        found = _from_run_json(root) if (root / RUN_FILE).is_file() else _scan(root)
    if force_policy is not None:
        variant = _stage3_meta(Path(force_policy)).get("variant", "fp2")
        found["force_policies"] = {variant: _abs(force_policy)}
    if compressor is not None:
        found["compressor"] = _abs(_require_stage2(Path(compressor)))
    if adapted is not None:
        found["adapted"] = _abs(_require_adapted(Path(adapted)))
    _fill_upstream(found)
    if found.get("adapted") is None:
        if run is not None:
            raise CheckpointError(
                f"{where}: holds no {RUN_FILE} and no stage outputs ({ADAPTED_FILE}, compressor/, "
                f"{STAGE3_FILE}); pass --adapted/--compressor/--force-policy"
            )
        raise CheckpointError("no run given: pass --run DIR or --adapted/--compressor/--force-policy")
    datasets = tuple(_abs(p) for p in demos) or _trained_on(found)
    if demos:
        found["task_demos"] = {}  # --demos replaces run.json's per-task demos
    return RunLayout(
        adapted=found["adapted"],
        compressor=found.get("compressor"),
        force_policies=dict(found["force_policies"]),
        task_demos=dict(found["task_demos"]),
        datasets=datasets,
        where=where,
    )


def _abs(path: str | os.PathLike[str]) -> str:
    return str(Path(path).resolve())


def _from_run_json(root: Path) -> dict[str, Any]:
    info = read_run(root)
    policies, demos = info["force_policies"], info["demos"]
    if not isinstance(policies, dict) or not isinstance(demos, dict):
        raise CheckpointError(f"--run {root}: {RUN_FILE}'s force_policies and demos must be JSON objects")
    return {
        "adapted": _abs(root / info["adapted"]),
        "compressor": _abs(root / info["compressor"]) if info["compressor"] else None,
        "force_policies": {k: _abs(root / v) for k, v in policies.items()},
        "task_demos": {k: (_abs(root / v),) for k, v in demos.items()},
    }


def _walk(root: Path, depth: int) -> Iterable[Path]:
    for child in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        yield child
        if depth > 1:
            yield from _walk(child, depth - 1)


def _is_stage2(path: Path) -> bool:
    return (path / "compressor").is_dir() and (path / "report.json").is_file()


def _scan(root: Path) -> dict[str, Any]:
    adapted, stage2, policies = [], [], {}
    for d in _walk(root, _SCAN_DEPTH):
        if (d / ADAPTED_FILE).is_file():
            adapted.append(d)
        elif _is_stage2(d):
            stage2.append(d)
        elif (d / STAGE3_FILE).is_file():
            variant = _stage3_meta(d).get("variant", "fp2")
            if variant in policies:
                raise CheckpointError(
                    f"--run {root}: two force policies of variant {variant!r} ({policies[variant]}, {d}); "
                    "pass --force-policy"
                )
            policies[variant] = _abs(d)
    found: dict[str, Any] = {"force_policies": policies, "task_demos": {}}
    for key, dirs, flag in (("adapted", adapted, "--adapted"), ("compressor", stage2, "--compressor")):
        if len(dirs) > 1:
            raise CheckpointError(
                f"--run {root}: several {key} outputs {[str(d) for d in dirs]}; pass {flag}"
            )
        if dirs:
            found[key] = _abs(dirs[0])
    return found


def _stage3_meta(path: Path) -> dict[str, Any]:
    return read_json_object(path / STAGE3_FILE, where=f"--force-policy {path}", hint=" (a stage-3 output?)")


def _require_stage2(path: Path) -> Path:
    if not _is_stage2(path):
        raise CheckpointError(
            f"--compressor {path}: expected a stage-2 output (compressor/ and report.json), "
            "written by `fp2 train compressor`"
        )
    return path


def _require_adapted(path: Path) -> Path:
    read_json_object(path / ADAPTED_FILE, where=f"--adapted {path}", hint=" (run `fp2 adapt` first)")
    return path


def _read_optional(path: Path) -> dict[str, Any]:
    try:
        value = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    return value if isinstance(value, dict) else {}


def _fill_upstream(found: dict[str, Any]) -> None:
    """π_F names its ψ (``fp2_stage3.json``: ``compressor`` = ``<stage 2>/compressor``); ψ names its
    adapted backend (``report.json``: ``adapted``)."""
    if found.get("compressor") is None and found["force_policies"]:
        _, policy = sorted(found["force_policies"].items())[0]
        recorded = _stage3_meta(Path(policy)).get("compressor")
        if recorded:
            found["compressor"] = str(Path(recorded).parent)
    if found.get("adapted") is None and found.get("compressor") is not None:
        recorded = _read_optional(Path(found["compressor"]) / "report.json").get("adapted")
        if recorded:
            found["adapted"] = str(recorded)


def _trained_on(found: Mapping[str, Any]) -> tuple[str, ...]:
    """The datasets the latest stage was trained on: π_F's, else ψ's token cache's, else stage 1's."""
    for _, policy in sorted(found["force_policies"].items()):
        datasets = _read_optional(Path(policy) / "report.json").get("datasets")
        if datasets:
            return tuple(datasets)
    if found.get("compressor") is not None:
        index = _read_optional(Path(found["compressor"]) / "token_cache" / "index.json")
        if index.get("datasets"):
            return tuple(index["datasets"])
    return tuple(_read_optional(Path(found["adapted"]) / ADAPTED_FILE).get("datasets", ()))

"""The one guard for a command's ``--out``: never destroy what the command did not write.

A writing command opens its output with :func:`command_output`. Before any work it refuses an ``--out``
that is a file, a non-empty directory that is not this command's own earlier output (recognised by the
marker file :data:`MARKER` it writes there), or one that is, contains or lies inside one of its inputs.
Its own unfinished output (marker state ``running``: an interrupted run) is continued, so training
resumes; its own finished output is replaced only with ``overwrite=True``. Stale temporaries beside
``--out`` (``.X.tmp-<pid>``, ``.X.old-<pid>``, ``.X.writing-<pid>``) and inside it are removed first.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from fp2 import __version__
from fp2.atomic_io import remove_stale_temporaries
from fp2.errors import FP2Error

MARKER = ".fp2-output.json"


class OutputError(FP2Error):
    """``--out`` would overwrite or delete something the command did not write."""


@dataclass(frozen=True)
class Input:
    """A path the command reads, named by its option (``--compressor``)."""

    flag: str
    path: Path
    out_may_lie_inside: bool = False  # e.g. eval's --run: runs/peg/eval/fp2 beside the run's artefacts


def inputs(flag: str, paths: Iterable[str | os.PathLike[str] | None], **kw: bool) -> list[Input]:
    return [Input(flag, Path(p), **kw) for p in paths if p is not None]


def read_marker(out: Path) -> dict | None:
    try:
        marker = json.loads((out / MARKER).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return marker if isinstance(marker, dict) else None


def check_inputs(out: Path, given: Iterable[Input]) -> None:
    target = out.resolve()
    for item in given:
        source = item.path.resolve()
        if target == source:
            raise OutputError(f"--out {out}: is the command's input {item.flag} {item.path}; choose another")
        if source.is_relative_to(target):
            raise OutputError(f"--out {out}: contains the command's input {item.flag} {item.path}")
        if target.is_relative_to(source) and not item.out_may_lie_inside:
            raise OutputError(f"--out {out}: lies inside the command's input {item.flag} {item.path}")


def check_output_dir(out: Path, command: str, *, overwrite: bool) -> str:
    """``"new"``, ``"continue"`` (own unfinished output) or ``"replace"``; raises on anything else."""
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: is a file; expected a new or empty directory")
    if not out.is_dir() or not any(out.iterdir()):
        return "new"
    marker = read_marker(out)
    if marker is None:
        raise OutputError(
            f"--out {out}: is a non-empty directory that `{command}` did not write (no {MARKER}); "
            "choose a new or empty directory"
        )
    if marker.get("command") != command:
        raise OutputError(
            f"--out {out}: holds the output of `{marker.get('command')}`, not `{command}`; choose another"
        )
    if overwrite:
        return "replace"
    if marker.get("state") == "complete":
        raise OutputError(f"--out {out}: holds a finished `{command}` output; pass --overwrite to replace it")
    return "continue"


def _write_marker(out: Path, command: str, state: str) -> None:
    tmp = out / f"{MARKER}.tmp"
    tmp.write_text(json.dumps({"command": command, "state": state, "fp2_version": __version__}) + "\n")
    os.replace(tmp, out / MARKER)


@contextlib.contextmanager
def command_output(
    out: str | os.PathLike[str],
    command: str,
    *,
    reads: Iterable[Input] = (),
    overwrite: bool = False,
) -> Iterator[Path]:
    """Check ``out`` for ``command`` (e.g. ``"fp2 train compressor"``), mark it, yield it, mark it done.

    On failure the marker stays (state ``running``) when the command left work to continue from
    (resume state, a token cache); an ``out`` holding nothing else is removed again."""
    out = Path(out)
    check_inputs(out, reads)
    remove_stale_temporaries(out.parent, out.name)
    action = check_output_dir(out, command, overwrite=overwrite)
    if action == "replace":
        for child in out.iterdir():
            shutil.rmtree(child) if child.is_dir() and not child.is_symlink() else child.unlink()
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out)
    _write_marker(out, command, "running")
    try:
        yield out
    except BaseException:
        if out.is_dir() and {p.name for p in out.iterdir()} <= {MARKER}:
            (out / MARKER).unlink(missing_ok=True)
            if created:
                out.rmdir()
        raise
    out.mkdir(parents=True, exist_ok=True)  # a stage may have swapped the whole directory
    _write_marker(out, command, "complete")


def check_output_file(out: str | os.PathLike[str], *, suffix: str, overwrite: bool) -> Path:
    """A single-file output (``fp2 video``): must end in ``suffix``; an existing one only with overwrite."""
    out = Path(out)
    if out.suffix.lower() != suffix:
        raise OutputError(f"--out {out}: expected a {suffix} file name")
    if out.is_dir():
        raise OutputError(f"--out {out}: is a directory; expected a {suffix} file name")
    if out.exists() and not overwrite:
        raise OutputError(f"--out {out}: already exists; pass --overwrite to replace it")
    return out

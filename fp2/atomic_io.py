"""Atomic writes: fill a temporary sibling, then swap it into place (directories; text files); no torch here.

Temporaries are named ``.X.tmp-<pid>`` (being filled), ``.X.old-<pid>`` (the previous ``X`` during the
swap) and ``.X.writing-<pid>`` (a dataset being recorded); :func:`remove_stale_temporaries` removes those
of processes that are gone, so the next write of ``X`` cleans up after a killed one.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
from collections.abc import Iterator, Mapping
from pathlib import Path


@contextlib.contextmanager
def atomic_directory(target: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary sibling of ``target`` to fill; on success it replaces ``target`` (which survives
    until then), on any exception it is removed. The one way FP2 writes a directory atomically."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(target.parent, target.name)
    tmp = target.with_name(f".{target.name}.tmp-{os.getpid()}")
    tmp.mkdir()
    try:
        yield tmp
        replace_dir(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def replace_dir(new: Path, target: Path) -> None:
    """Swap ``new`` into ``target``: the old directory survives until the new one is in place."""
    if not target.exists():
        os.replace(new, target)
        return
    old = target.with_name(f".{target.name}.old-{os.getpid()}")
    if old.exists():
        shutil.rmtree(old)
    os.replace(target, old)
    try:
        os.replace(new, target)
    except BaseException:
        os.replace(old, target)
        raise
    shutil.rmtree(old, ignore_errors=True)


def write_files(root: Path, files: Mapping[str, bytes]) -> None:
    """Write ``{relative path: bytes}`` under ``root``, creating sub-directories (e.g. a peft adapter)."""
    for name, payload in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(payload)


_TEMPORARY = re.compile(r"^\.(?P<name>.+)\.(?P<kind>tmp|old|writing)-(?P<pid>\d+)$")


def _process_gone(pid: int) -> bool:
    if pid == os.getpid():  # called before this process makes its own: any such entry is a leftover
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def remove_stale_temporaries(directory: str | os.PathLike[str], name: str | None = None) -> None:
    """Remove the temporaries (of ``name`` only, if given) in ``directory`` whose process is gone.

    A ``.X.old-<pid>`` whose ``X`` is missing is the last complete ``X`` of a swap that was killed
    halfway, so it is moved back instead of removed."""
    directory = Path(directory)
    if not directory.is_dir():
        return
    for entry in directory.iterdir():
        m = _TEMPORARY.match(entry.name)
        if m is None or (name is not None and m["name"] != name) or not _process_gone(int(m["pid"])):
            continue
        original = directory / m["name"]
        if m["kind"] == "old" and not original.exists():
            os.replace(entry, original)
        elif entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)


def atomic_write_texts(files: Mapping[str | os.PathLike[str], str]) -> None:
    """Write each ``{path: text}`` to a temporary sibling ``.X.tmp-<pid>`` first, then rename them all into
    place: a failure while writing leaves every target as it was (a reader never sees half a file)."""
    staged: list[tuple[Path, Path]] = []
    try:
        for target, text in files.items():
            path = Path(target)
            path.parent.mkdir(parents=True, exist_ok=True)
            remove_stale_temporaries(path.parent, path.name)
            tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
            tmp.write_text(text)
            staged.append((tmp, path))
        for tmp, path in staged:
            os.replace(tmp, path)
    except BaseException:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        raise

"""Content fingerprints of a command's inputs, so a stage can tell "the same input" from "the same path".

A fingerprint is a short sha256 hex digest. Files up to :data:`FULL_HASH_BYTES` are hashed whole; larger
ones (multi-GB backend weights) by size plus their first and last MiB, which catches a replaced or
truncated file without reading it all. A dataset's fingerprint covers ``meta/info.json``, the episode
index (``meta/episodes``, ``meta/tasks.parquet``) and the data files (``data/``), not labels or caches
that FP2 writes beside them.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from pathlib import Path

FULL_HASH_BYTES = 64 << 20
_EDGE = 1 << 20
DATASET_PARTS = ("meta/info.json", "meta/tasks.parquet", "meta/episodes", "data")


def _files(root: Path, parts: Iterable[str] | None) -> list[Path]:
    tops = [root / p for p in parts] if parts is not None else [root]
    found: list[Path] = []
    for top in tops:
        if top.is_file():
            found.append(top)
        elif top.is_dir():
            found.extend(p for p in top.rglob("*") if p.is_file() and not p.name.startswith("."))
    return sorted(found)


def tree_fingerprint(root: str | os.PathLike[str], parts: Iterable[str] | None = None) -> str:
    """Fingerprint of the files under ``root`` (only ``parts``, relative paths, if given)."""
    root = Path(root)
    digest = hashlib.sha256()
    for path in _files(root, parts):
        size = path.stat().st_size
        digest.update(f"{path.relative_to(root).as_posix()}\0{size}\0".encode())
        with path.open("rb") as f:
            if size <= FULL_HASH_BYTES:
                digest.update(f.read())
            else:
                digest.update(f.read(_EDGE))
                f.seek(size - _EDGE)
                digest.update(f.read(_EDGE))
    return digest.hexdigest()[:16]


def dataset_fingerprint(root: str | os.PathLike[str]) -> str:
    """A LeRobotDataset's fingerprint: info.json, episode index and data files."""
    return tree_fingerprint(root, DATASET_PARTS)


def datasets_fingerprints(roots: Iterable[str | os.PathLike[str]]) -> list[str]:
    return [dataset_fingerprint(r) for r in roots]

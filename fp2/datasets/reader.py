"""Read FP2 / lerobot datasets as per-episode NumPy arrays (no images), with clear errors on bad data."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fp2.datasets.features import WRENCH_KEY
from fp2.datasets.quiet import no_hf_progress_bars, quiet_loaders, video_backend
from fp2.errors import FP2Error


class DatasetError(FP2Error, ValueError):
    """A dataset lacks a required feature or holds invalid values; the message names episode and key."""


@dataclass(frozen=True)
class EpisodeArrays:
    """One episode's low-dimensional columns: ``arrays[key]`` is ``(T, dim)``; ``task`` its instruction."""

    episode_index: int
    arrays: dict[str, np.ndarray]
    task: str
    fps: float

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self.arrays:
            raise DatasetError(
                f"episode {self.episode_index}: no feature {key!r} (has {sorted(self.arrays)})"
            )
        return self.arrays[key]

    @property
    def length(self) -> int:
        return len(next(iter(self.arrays.values())))


def open_dataset(root: str | os.PathLike[str], **kwargs: Any) -> Any:
    """Open a local LeRobotDataset (never the hub), quietly (:mod:`fp2.datasets.quiet`)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    path = Path(root)
    info = path / "meta" / "info.json"
    if not info.is_file():
        raise DatasetError(f"dataset {path}: not a LeRobotDataset v3 directory (no meta/info.json)")
    try:
        json.loads(info.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"dataset {path}: meta/info.json is not valid JSON ({e})") from e
    kwargs.setdefault("video_backend", video_backend())
    with quiet_loaders(), no_hf_progress_bars():
        try:
            return LeRobotDataset(f"local/{path.name}", root=path, **kwargs)
        except Exception as e:  # the loader's errors (arrow, datasets) say neither dataset nor file
            raise DatasetError(f"dataset {path}: cannot be read: {_root_cause(e)}") from e


def _root_cause(error: BaseException) -> str:
    while error.__cause__ is not None or error.__context__ is not None:
        error = error.__cause__ or error.__context__  # type: ignore[assignment]
    return f"{type(error).__name__}: {error}"


def _data_columns(root: Path) -> set[str]:
    """Column names the data parquet files actually hold (info.json may declare more)."""
    import pyarrow.parquet as pq

    names: set[str] | None = None
    for f in sorted((root / "data").rglob("*.parquet")):
        cols = set(pq.read_schema(f).names)
        names = cols if names is None else names & cols
    return names or set()


def load_episode_arrays(root_or_dataset: Any, keys: tuple[str, ...] | None = None) -> list[EpisodeArrays]:
    """All episodes' float features (default: every non-image feature) as NumPy arrays."""
    ds = open_dataset(root_or_dataset) if isinstance(root_or_dataset, (str, os.PathLike)) else root_or_dataset
    features = ds.meta.features
    if keys is None:
        keys = tuple(
            k for k, f in features.items() if f["dtype"] in ("float32", "float64") and k != "timestamp"
        )
    for key in keys:
        if key not in features:
            raise DatasetError(f"dataset {ds.root}: has no feature {key!r} (has {sorted(features)})")
    stored = _data_columns(Path(ds.root))
    absent = [k for k in keys if k not in stored]
    if stored and absent:
        raise DatasetError(
            f"dataset {ds.root}: meta/info.json declares {absent} but the data files under data/ have no "
            f"such column (they have {sorted(stored)})"
        )
    table = ds.hf_dataset.with_format("numpy")

    def column(key: str) -> np.ndarray:
        # One batch read per column: iterating `table[key]` row by row is ~250× slower (12 s per 10k rows).
        values = table.select_columns([key])[:][key]
        return np.stack(values) if values.dtype == object else np.asarray(values)

    episode_index = column("episode_index").reshape(-1)
    task_index = column("task_index").reshape(-1)
    columns = {k: column(k).astype(np.float32) for k in keys}
    tasks = ds.meta.tasks
    task_names = {int(i): str(name) for name, i in zip(tasks.index, tasks["task_index"], strict=True)}
    out = []
    for ep in np.unique(episode_index):
        rows = np.flatnonzero(episode_index == ep)
        arrays = {k: v[rows].reshape(len(rows), -1) for k, v in columns.items()}
        out.append(
            EpisodeArrays(int(ep), arrays, task_names.get(int(task_index[rows[0]]), ""), float(ds.fps))
        )
    return out


def dataset_task(root: str | os.PathLike[str]) -> str | None:
    """The FP2 sim task that recorded the dataset, or None for other datasets: from the wrench feature's
    ``info`` in ``meta/info.json`` (kept by lerobot's dataset tools), else ``meta/fp2.json`` (older
    datasets)."""
    import json

    from fp2.datasets.features import FP2_META_FILE, RECORDED_TASK_INFO_KEY

    meta = Path(root) / "meta"
    info_path = meta / "info.json"
    if info_path.is_file():
        wrench = json.loads(info_path.read_text()).get("features", {}).get(WRENCH_KEY) or {}
        task = (wrench.get("info") or {}).get(RECORDED_TASK_INFO_KEY)
        if task is not None:
            return str(task)
    path = meta / FP2_META_FILE
    return json.loads(path.read_text()).get("task") if path.is_file() else None


def require_wrench(episodes: list[EpisodeArrays], *, key: str = WRENCH_KEY) -> None:
    """Refuse datasets without a finite 6-D wrench: stage 3 must never train on a silent zero."""
    for ep in episodes:
        if key not in ep.arrays:
            raise DatasetError(
                f"episode {ep.episode_index}: no {key!r} feature; force-policy training needs a 6-D wrench "
                "(robot-on-environment, TCP frame, N/Nm — see docs/training.md 'Wrench feature')"
            )
        w = ep.arrays[key]
        if w.ndim != 2 or w.shape[1] != 6:
            raise DatasetError(f"episode {ep.episode_index}: {key!r} has shape {w.shape}, expected (T, 6)")
        bad = np.flatnonzero(~np.all(np.isfinite(w), axis=1))
        if bad.size:
            raise DatasetError(
                f"episode {ep.episode_index}: {key!r} has NaN/Inf at {bad.size} frame(s), "
                f"first at frame {bad[0]}"
            )

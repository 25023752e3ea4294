"""Label a LeRobotDataset in place: ``<root>/fp2_labels/{labels.safetensors, labels.json}`` beside its data.

The labels directory is written to a temporary sibling and swapped in only when complete, so a
crash never leaves half a label set, and an older one survives until the new one is in place.
lerobot ignores the extra directory. Rows follow the dataset's global frame order; ``episode_index``
and ``frame_index`` travel with them and :func:`load_labels` checks them against the dataset.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file, save_file

from fp2 import __version__
from fp2.atomic_io import atomic_directory
from fp2.config import config_from_dict, config_to_dict
from fp2.datasets.features import TWIST_KEY, WRENCH_KEY
from fp2.datasets.reader import load_episode_arrays, open_dataset, require_wrench
from fp2.labels.config import LabelConfig, label_config_for
from fp2.labels.evaluate import STATE_KEY, recover_episode
from fp2.labels.frames import frames_from_6d
from fp2.labels.recover import LabelError, RecoveredLabels

LABELS_DIR = "fp2_labels"
LABELS_FILE = "labels.safetensors"
HEADER_FILE = "labels.json"
LABELS_TYPE = "fp2_labels"
FORMAT_VERSION = 1
_FIELDS_6 = ("frame_6d", "mask", "wrench", "frame_6d_pre_lead", "mask_pre_lead", "wrench_pre_lead")


@dataclass(frozen=True)
class LabelSet:
    """Labels of a whole dataset: ``episodes[episode_index]`` plus how they were made."""

    config: LabelConfig
    lead: bool
    twist_source: str
    episodes: dict[int, RecoveredLabels]

    def __getitem__(self, episode_index: int) -> RecoveredLabels:
        if episode_index not in self.episodes:
            raise LabelError(f"labels: no episode {episode_index} (have {sorted(self.episodes)})")
        return self.episodes[episode_index]


def labels_dir(root: str | os.PathLike[str]) -> Path:
    return Path(root) / LABELS_DIR


LABEL_SOURCES = ("recovered", "expert")


def recover_dataset_labels(
    root: str | os.PathLike[str],
    config: LabelConfig | str | None = None,
    *,
    lead: bool = True,
    source: str = "recovered",
) -> tuple[dict[str, np.ndarray], dict]:
    """Labels of every episode of the dataset at ``root``: ``(columns, header)``.

    ``source="recovered"``: recovered from the measured wrench and motion (any dataset).
    ``source="expert"``: a sim dataset's own ``expert.*`` commands (:mod:`fp2.labels.expert`) — e.g. an
    on-policy correction set whose ``expert.*`` are the task regulator's answers (``fp2 corrections``).

    ``columns``: name → ``(N, …)`` arrays in the dataset's episode order (rows of one episode in frame
    order; ``episode_index`` and ``frame_index`` among them); ``header``: how they were made (the
    ``labels.json`` written by :func:`label_dataset`).
    """
    from fp2.labels.expert import EXPERT_KEYS, expert_labels

    if source not in LABEL_SOURCES:
        raise LabelError(f"label source {source!r}: expected one of {LABEL_SOURCES}")
    cfg = label_config_for(config) if isinstance(config, str) else (config or LabelConfig())
    ds = open_dataset(root)
    has_twist = TWIST_KEY in ds.meta.features
    keys = (STATE_KEY, WRENCH_KEY, *((TWIST_KEY,) if has_twist else ()))
    if source == "expert":
        missing = [k for k in EXPERT_KEYS if k not in ds.meta.features]
        if missing:
            raise LabelError(f"dataset {root}: no {missing} features; expert labels need a sim dataset")
        keys += EXPERT_KEYS
    if STATE_KEY not in ds.meta.features:
        raise LabelError(f"dataset {root}: no {STATE_KEY!r} feature (the TCP pose + gripper) to label from")
    if WRENCH_KEY not in ds.meta.features:
        raise LabelError(f"dataset {root}: no {WRENCH_KEY!r} feature; labels need a 6-D wrench")
    episodes = load_episode_arrays(ds, keys)
    require_wrench(episodes)
    columns: dict[str, list[np.ndarray]] = {k: [] for k in (*_FIELDS_6, "contact", "mode", "confidence")}
    columns["episode_index"], columns["frame_index"] = [], []
    for ep in episodes:
        rec = expert_labels(ep, cfg, lead=lead) if source == "expert" else recover_episode(ep, cfg, lead=lead)
        for key in (*_FIELDS_6, "confidence"):
            columns[key].append(np.asarray(getattr(rec, key), dtype=np.float32))
        columns["contact"].append(rec.contact.astype(np.uint8))
        columns["mode"].append(rec.mode.astype(np.int64))
        columns["episode_index"].append(np.full(len(rec), ep.episode_index, dtype=np.int64))
        columns["frame_index"].append(np.arange(len(rec), dtype=np.int64))
    tensors = {k: np.ascontiguousarray(np.concatenate(v)) for k, v in columns.items()}
    header = {
        "type": LABELS_TYPE,
        "format_version": FORMAT_VERSION,
        "fp2_version": __version__,
        "config": config_to_dict(cfg),
        "lead": lead,
        "source": source,
        "twist_source": TWIST_KEY if has_twist else "finite differences of observation.state",
        "fps": float(ds.fps),
        "episodes": {str(ep.episode_index): ep.length for ep in episodes},
    }
    return tensors, header


def label_dataset(
    root: str | os.PathLike[str],
    config: LabelConfig | str | None = None,
    *,
    lead: bool = True,
    source: str = "recovered",
) -> Path:
    """Recover labels for every episode of the dataset at ``root`` and write them beside it.

    Args:
        root: a local LeRobotDataset v3 with ``observation.state`` and ``observation.wrench``
            (``observation.twist`` is used when present, else the pose is differentiated).
        config: a :class:`LabelConfig`, a task name of ``TASK_LABEL_CONFIGS``, or None (defaults).
        lead: store lead-the-switch targets (the pre-lead labels are always stored too).
        source: ``"recovered"`` or ``"expert"`` (see :func:`recover_dataset_labels`).

    Returns the labels directory ``<root>/fp2_labels``.
    """
    tensors, header = recover_dataset_labels(root, config, lead=lead, source=source)
    target = labels_dir(root)
    with atomic_directory(target) as tmp:
        save_file(tensors, str(tmp / LABELS_FILE), metadata={"type": LABELS_TYPE, "fp2_version": __version__})
        (tmp / HEADER_FILE).write_text(json.dumps(header, indent=2, sort_keys=True) + "\n")
    return target


def _dataset_lengths(root: Path) -> dict[int, int]:
    """Episode lengths from the dataset's metadata (no frame data is read)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    if not (root / "meta" / "info.json").is_file():
        raise LabelError(f"dataset {root}: not a LeRobotDataset v3 directory (no meta/info.json)")
    episodes = LeRobotDatasetMetadata(f"local/{root.name}", root=root).episodes
    return {int(e): int(n) for e, n in zip(episodes["episode_index"], episodes["length"], strict=True)}


def load_labels(root: str | os.PathLike[str], *, check_dataset: bool = True) -> LabelSet:
    """Read labels written by :func:`label_dataset`; checks they match the dataset's episodes.

    Raises :class:`LabelError` naming the problem when the labels are missing, of another type or
    format version, or when their episodes or lengths differ from the dataset's (relabel then).
    """
    root = Path(root)
    directory = labels_dir(root)
    if not (directory / HEADER_FILE).is_file() or not (directory / LABELS_FILE).is_file():
        raise LabelError(
            f"dataset {root}: no labels at {directory} (expected {HEADER_FILE} and {LABELS_FILE}); "
            "write them with fp2.labels.label_dataset(root)"
        )
    header = json.loads((directory / HEADER_FILE).read_text())
    tensors = load_file(str(directory / LABELS_FILE))
    return label_set(tensors, header, directory, dataset_root=root if check_dataset else None)


def label_set(
    tensors: dict[str, np.ndarray], header: dict, where: Path, *, dataset_root: Path | None
) -> LabelSet:
    """The :class:`LabelSet` of stored label ``tensors`` and their ``header`` (from ``where``), checked
    against the episodes of the dataset at ``dataset_root`` unless that is None."""
    directory = where
    if header.get("type") != LABELS_TYPE or header.get("format_version") != FORMAT_VERSION:
        raise LabelError(
            f"{directory}: type {header.get('type')!r} format {header.get('format_version')!r}, "
            f"expected {LABELS_TYPE!r} format {FORMAT_VERSION}"
        )
    cfg = config_from_dict(LabelConfig, header["config"], where=f"{directory}:config")
    lengths = {int(k): int(v) for k, v in header["episodes"].items()}
    total = sum(lengths.values())
    for key, arr in tensors.items():
        if len(arr) != total:
            raise LabelError(f"{directory}: {key} has {len(arr)} rows, the header lists {total} frames")
    if dataset_root is not None:
        actual = _dataset_lengths(dataset_root)
        if actual != lengths:
            diff = {e: (lengths.get(e), actual.get(e)) for e in sorted(set(actual) | set(lengths))}
            diff = {e: v for e, v in diff.items() if v[0] != v[1]}
            raise LabelError(
                f"{directory}: labels do not match the dataset's episodes (episode: (labelled, actual) "
                f"lengths) {diff}; relabel with label_dataset"
            )
    episodes: dict[int, RecoveredLabels] = {}
    for ep in sorted(lengths):
        rows = np.flatnonzero(tensors["episode_index"] == ep)
        if len(rows) != lengths[ep] or not np.array_equal(tensors["frame_index"][rows], np.arange(len(rows))):
            raise LabelError(f"{directory}: episode {ep} rows are missing or out of order; relabel")
        t = {k: v[rows].astype(np.float64) for k, v in tensors.items() if k in (*_FIELDS_6, "confidence")}
        episodes[ep] = RecoveredLabels(
            frame=frames_from_6d(t["frame_6d"]),
            frame_6d=t["frame_6d"],
            mask=t["mask"],
            wrench=t["wrench"],
            contact=tensors["contact"][rows].astype(bool),
            mode=tensors["mode"][rows],
            confidence=t["confidence"],
            frame_pre_lead=frames_from_6d(t["frame_6d_pre_lead"]),
            frame_6d_pre_lead=t["frame_6d_pre_lead"],
            mask_pre_lead=t["mask_pre_lead"],
            wrench_pre_lead=t["wrench_pre_lead"],
            lead=bool(header["lead"]),
        )
    return LabelSet(
        config=cfg, lead=bool(header["lead"]), twist_source=str(header["twist_source"]), episodes=episodes
    )

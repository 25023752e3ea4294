"""Recovered labels as dataset features: a new LeRobotDataset written by lerobot's own ``add_features``.

``write_label_features(D, X)`` writes X = D plus one feature per label column (``label.frame_6d``,
``label.mask``, ``label.wrench``, their ``_pre_lead`` forms, ``label.contact``, ``label.mode``,
``label.confidence``). How the labels were made (label config, lead, twist source: the side-car's
``labels.json``) is kept in the ``info`` block of ``label.mask`` in ``meta/info.json``, which lerobot's
dataset tools carry over like the wrench feature's. :func:`read_label_features` reads them back (None
when the dataset has none); stage 3 uses them instead of recovering labels again.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from fp2.labels.config import LabelConfig
from fp2.labels.dataset import LabelSet, label_set, recover_dataset_labels
from fp2.labels.recover import LabelError

PREFIX = "label."
HEADER_INFO_KEY = "fp2_labels"
HEADER_FEATURE = f"{PREFIX}mask"
COLUMNS: dict[str, tuple[str, int]] = {
    "frame_6d": ("float32", 6),
    "mask": ("float32", 6),
    "wrench": ("float32", 6),
    "frame_6d_pre_lead": ("float32", 6),
    "mask_pre_lead": ("float32", 6),
    "wrench_pre_lead": ("float32", 6),
    "confidence": ("float32", 1),
    "contact": ("int64", 1),
    "mode": ("int64", 1),
}
"""Label column → (feature dtype, width)."""


def has_label_features(root: str | os.PathLike[str]) -> bool:
    """Whether ``meta/info.json`` of the dataset at ``root`` declares FP2's label features."""
    import json

    info = Path(root) / "meta" / "info.json"
    return info.is_file() and HEADER_FEATURE in json.loads(info.read_text()).get("features", {})


def write_label_features(
    root: str | os.PathLike[str],
    out: str | os.PathLike[str],
    config: LabelConfig | str | None = None,
    *,
    lead: bool = True,
) -> Path:
    """Recover the labels of the dataset at ``root`` and write ``root`` + label features into ``out``
    (a new or empty directory; lerobot's ``add_features`` builds the copy beside it first).

    Returns ``out``."""
    from lerobot.datasets import dataset_tools

    from fp2.datasets import open_dataset
    from fp2.datasets.quiet import no_hf_progress_bars, no_tqdm, quiet_loaders

    root, out = Path(root), Path(out)
    ds = open_dataset(root)
    if any(name.startswith(PREFIX) for name in ds.meta.features):
        raise LabelError(f"dataset {root}: already has label features ({PREFIX}*); label its source instead")
    tensors, header = recover_dataset_labels(root, config, lead=lead)
    stored = ds.hf_dataset.with_format("numpy")
    order_ok = np.array_equal(
        np.asarray(stored["episode_index"]), tensors["episode_index"]
    ) and np.array_equal(np.asarray(stored["frame_index"]), tensors["frame_index"])
    if not order_ok:
        raise LabelError(f"dataset {root}: frames are not stored episode by episode in frame order")
    features = {}
    for name, (dtype, width) in COLUMNS.items():
        info: dict = {"dtype": dtype, "shape": [width], "names": None}
        if PREFIX + name == HEADER_FEATURE:
            info["info"] = {HEADER_INFO_KEY: header}
        values = tensors[name].astype(dtype).reshape(len(tensors[name]), width)
        features[PREFIX + name] = (values, info)
    staging = out.parent / f".{out.name}.tmp-{os.getpid()}"  # add_features wants a directory of its own
    try:
        with quiet_loaders(), no_hf_progress_bars(), no_tqdm(dataset_tools):
            dataset_tools.add_features(ds, features, output_dir=staging, repo_id=f"local/{out.name}")
        out.mkdir(parents=True, exist_ok=True)
        for child in staging.iterdir():
            child.rename(out / child.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out


def read_label_features(root: str | os.PathLike[str]) -> LabelSet | None:
    """The labels stored as features of the dataset at ``root`` (checked against its episodes), or None
    when it has none."""
    if not has_label_features(root):
        return None
    from fp2.datasets import open_dataset

    ds = open_dataset(root)
    header = (ds.meta.features[HEADER_FEATURE].get("info") or {}).get(HEADER_INFO_KEY)
    where = Path(root) / "meta" / "info.json"
    if not isinstance(header, dict):
        raise LabelError(
            f"{where}: {HEADER_FEATURE} has no '{HEADER_INFO_KEY}' info (how the labels were made)"
        )
    missing = [PREFIX + n for n in COLUMNS if PREFIX + n not in ds.meta.features]
    if missing:
        raise LabelError(
            f"dataset {root}: label features {missing} are missing (removed by an edit?); relabel"
        )
    table = ds.hf_dataset.with_format("numpy")
    tensors = {name: np.stack(table[PREFIX + name]).reshape(len(table), -1) for name in COLUMNS}
    for name in ("confidence", "contact", "mode"):
        tensors[name] = tensors[name][:, 0]
    tensors["episode_index"] = np.asarray(table["episode_index"])
    tensors["frame_index"] = np.asarray(table["frame_index"])
    # Episodes may have been deleted or re-indexed by lerobot's tools since labelling: check the dataset.
    lengths = {
        int(e): int(n) for e, n in zip(*np.unique(tensors["episode_index"], return_counts=True), strict=True)
    }
    return label_set(tensors, {**header, "episodes": lengths}, where, dataset_root=Path(root))


__all__ = ["COLUMNS", "PREFIX", "has_label_features", "read_label_features", "write_label_features"]

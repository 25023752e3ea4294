"""Recovered labels as dataset features: written with lerobot's tools, kept by its edits, read by stage 3."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import numpy as np
import pytest

from fp2.labels import label_dataset, load_labels
from fp2.labels.features import has_label_features, read_label_features, write_label_features
from fp2.labels.recover import LabelError

tools = pytest.importorskip("lerobot.datasets.dataset_tools")

FIELDS = ("frame_6d", "mask", "wrench", "mask_pre_lead", "wrench_pre_lead", "confidence", "contact", "mode")


@pytest.fixture(scope="module")
def labelled(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(demos, demos + label features); the demos are test_cli_safety's two-episode presses."""
    path = Path(__file__).with_name("test_cli_safety.py")
    spec = importlib.util.spec_from_file_location("_cli_safety", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    make_demos = module.make_demos
    root = tmp_path_factory.mktemp("features")
    demos = make_demos(root / "A", seed=3)
    return demos, write_label_features(demos, root / "X", "insert_peg")


def _same(a, b) -> None:
    for key in FIELDS:
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)


def test_features_hold_the_same_labels_as_the_side_car(labelled: tuple[Path, Path], tmp_path: Path) -> None:
    demos, out = labelled
    side = tmp_path / "side"
    shutil.copytree(demos, side)
    label_dataset(side, "insert_peg")
    expected, got = load_labels(side), read_label_features(out)
    assert got is not None and has_label_features(out) and not has_label_features(demos)
    assert got.config == expected.config and got.lead == expected.lead
    assert sorted(got.episodes) == sorted(expected.episodes)
    for ep in expected.episodes:
        _same(got[ep], expected[ep])
    assert read_label_features(demos) is None


def test_label_features_survive_lerobot_delete_episodes(labelled: tuple[Path, Path], tmp_path: Path) -> None:
    from fp2.datasets import open_dataset

    _, out = labelled
    before = read_label_features(out)
    tools.delete_episodes(open_dataset(out), [0], output_dir=tmp_path / "cut")
    after = read_label_features(tmp_path / "cut")
    assert after is not None and sorted(after.episodes) == [0]  # lerobot re-indexes the episodes
    _same(after[0], before[1])


def test_relabelling_a_labelled_dataset_is_refused(labelled: tuple[Path, Path], tmp_path: Path) -> None:
    with pytest.raises(LabelError, match="already has label features"):
        write_label_features(labelled[1], tmp_path / "again")


def test_stage3_reads_the_label_features_instead_of_recovering(
    labelled: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    import fp2.labels.evaluate as evaluate
    from fp2.datasets import load_episode_arrays
    from fp2.training.force_policy_stage import _episode_labels

    demos, out = labelled
    episodes = load_episode_arrays(out, ("observation.state", "observation.wrench"))

    def no_recovery(*args, **kwargs):
        raise AssertionError("stage 3 recovered labels although the dataset stores them")

    monkeypatch.setattr(evaluate, "recover_episode", no_recovery)
    got = _episode_labels(out, episodes, None)
    stored = read_label_features(out)
    for ep, labels in zip(episodes, got, strict=True):
        _same(labels, stored[ep.episode_index])
    with pytest.raises(AssertionError, match="recovered labels"):  # a dataset without them: recovered
        _episode_labels(demos, load_episode_arrays(demos, ("observation.state", "observation.wrench")), None)

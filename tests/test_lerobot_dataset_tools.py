"""The recording task survives lerobot's own dataset tools (what ``lerobot-edit-dataset`` runs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fp2.datasets import DemoWriter, dataset_task, demo_features, open_dataset

tools = pytest.importorskip("lerobot.datasets.dataset_tools")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("tools") / "demos"
    features = demo_features(image_hw=(64, 64), task="wipe_curve")  # video encoders need >= 64 px
    rng = np.random.default_rng(0)
    with DemoWriter(root, features=features, fps=50) as writer:
        for _ in range(3):
            for _ in range(5):
                frame: dict = {"task": "wipe the marked regions of the curved surface"}
                for key, spec in features.items():
                    if spec["dtype"] == "image":
                        frame[key] = rng.integers(0, 255, spec["shape"], dtype=np.uint8)
                    else:
                        frame[key] = rng.normal(size=spec["shape"]).astype(np.float32)
                writer.add_frame(frame)
            writer.save_episode()
    return root


def test_recorded_task_is_in_the_wrench_feature_info(recorded: Path) -> None:
    assert open_dataset(recorded).meta.features["observation.wrench"]["info"]["fp2_task"] == "wipe_curve"
    assert dataset_task(recorded) == "wipe_curve"


@pytest.mark.parametrize("edit", ["delete_episodes", "split", "remove_feature", "convert_image_to_video"])
def test_task_survives_lerobot_dataset_edits(recorded: Path, tmp_path: Path, edit: str) -> None:
    ds = open_dataset(recorded)
    out = tmp_path / edit
    if edit == "delete_episodes":
        tools.delete_episodes(ds, [0], output_dir=out)
    elif edit == "split":
        tools.split_dataset(ds, {"train": [0, 1], "val": [2]}, output_dir=out)
        out = out / "val"
    elif edit == "remove_feature":
        tools.remove_feature(ds, "expert.phase", output_dir=out)
    else:
        tools.convert_image_to_video_dataset(ds, output_dir=out, num_workers=1)
    assert not (out / "meta" / "fp2.json").exists()  # lerobot's tools keep no unknown meta file
    assert dataset_task(out) == "wipe_curve"

"""Writing and opening FP2 datasets prints nothing of lerobot's: no torchcodec traceback, no ``Map:`` bar."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = """
import sys
import numpy as np
from fp2.datasets import DemoWriter, demo_features, load_episode_arrays, open_dataset

features = demo_features(image_hw=(8, 8))
rng = np.random.default_rng(0)
with DemoWriter(sys.argv[1], features=features, fps=50) as writer:
    for _ in range(2):
        for t in range(40):
            frame = {"task": "wipe"}
            for key, spec in features.items():
                if spec["dtype"] == "image":
                    frame[key] = rng.integers(0, 255, spec["shape"], dtype=np.uint8)
                else:
                    frame[key] = rng.normal(size=spec["shape"]).astype(np.float32)
            writer.add_frame(frame)
        writer.save_episode()
ds = open_dataset(sys.argv[1])
print(ds._video_backend, len(load_episode_arrays(ds)))  # lerobot keeps no public name for it
"""


def test_writing_and_opening_a_dataset_is_quiet(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path / "d")], capture_output=True, text=True, check=True
    )
    backend, episodes = res.stdout.split()
    assert backend in ("pyav", "torchcodec") and episodes == "2"
    for noise in ("Traceback", "torchcodec", "Map:", "%|"):
        assert noise not in res.stderr, f"stderr holds {noise!r}:\n{res.stderr[:2000]}"

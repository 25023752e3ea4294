"""Write demonstrations as a local LeRobotDataset v3 (PNG images, no hub), atomically."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from fp2.atomic_io import remove_stale_temporaries, replace_dir
from fp2.datasets.quiet import no_hf_progress_bars, video_backend


class DemoWriter:
    """Collects frames episode by episode; the dataset appears at ``root`` only after :meth:`close`.

    Frames are written into a temporary sibling directory that is renamed into place at the end, so an
    interrupted recording never leaves a half-written dataset and never touches an existing one.

    Example::

        with DemoWriter(out, features=demo_features(), fps=50) as w:
            for step in episode:
                w.add_frame({"observation.state": ..., "task": "insert the peg", ...})
            w.save_episode()
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        *,
        features: dict[str, dict[str, Any]],
        fps: int = 50,
        repo_id: str | None = None,
        robot_type: str = "fp2_sim_panda",
        overwrite: bool = False,
    ) -> None:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset  # heavy: import lazily

        self.root = Path(root)
        if self.root.exists() and not overwrite:
            raise FileExistsError(
                f"--out {self.root}: already exists (choose a new directory or pass overwrite)"
            )
        self._features = features
        self._tmp = self.root.with_name(f".{self.root.name}.writing-{os.getpid()}")
        remove_stale_temporaries(self.root.parent, self.root.name)  # a killed recording's leftovers
        self._tmp.parent.mkdir(parents=True, exist_ok=True)
        self.dataset = LeRobotDataset.create(
            repo_id or f"local/{self.root.name}",
            fps=fps,
            features=features,
            root=self._tmp,
            robot_type=robot_type,
            use_videos=False,
            video_backend=video_backend(),
        )
        self.num_episodes = 0
        self._frames_in_episode = 0
        self._closed = False

    def add_frame(self, frame: dict[str, Any]) -> None:
        """One 50 Hz frame: every feature key plus ``"task"`` (the instruction string)."""
        if "task" not in frame:
            raise KeyError("DemoWriter.add_frame: frame is missing 'task' (the instruction text)")
        missing = [k for k in self._features if k not in frame]
        if missing:
            raise KeyError(f"DemoWriter.add_frame: frame is missing feature(s) {missing}")
        clean: dict[str, Any] = {"task": frame["task"]}
        for key, spec in self._features.items():
            value = np.asarray(frame[key])
            if spec["dtype"] == "float32":
                value = value.astype(np.float32).reshape(spec["shape"])
                if not np.all(np.isfinite(value)):
                    raise ValueError(f"DemoWriter.add_frame: {key} contains NaN or Inf")
            elif spec["dtype"] == "image":
                want = tuple(spec["shape"])
                if value.shape != want or value.dtype != np.uint8:
                    got = f"{value.dtype} {value.shape}"
                    raise ValueError(f"DemoWriter.add_frame: {key} expected uint8 {want}, got {got}")
            clean[key] = value
        self.dataset.add_frame(clean)
        self._frames_in_episode += 1

    def save_episode(self) -> None:
        if self._frames_in_episode == 0:
            raise ValueError("DemoWriter.save_episode: the episode has no frames")
        with no_hf_progress_bars():  # its per-episode ``Map:`` bar would print through the caller's
            self.dataset.save_episode()
        self.num_episodes += 1
        self._frames_in_episode = 0

    def discard_episode(self) -> None:
        """Drop the frames of the current episode (e.g. a failed expert attempt)."""
        self.dataset.clear_episode_buffer()
        self._frames_in_episode = 0

    def close(self) -> Path:
        """Finalize and move the dataset into place."""
        if self._closed:
            return self.root
        if self._frames_in_episode:
            self.discard_episode()
        with no_hf_progress_bars():
            self.dataset.finalize()
        if self.num_episodes == 0:
            self.abort()
            raise ValueError(f"DemoWriter: no episode was saved; nothing written to {self.root}")
        replace_dir(self._tmp, self.root)
        self._closed = True
        return self.root

    def abort(self) -> None:
        shutil.rmtree(self._tmp, ignore_errors=True)
        self._closed = True

    def __enter__(self) -> DemoWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

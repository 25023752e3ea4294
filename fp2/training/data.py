"""Demonstration data for the RFM stages: lerobot-style samples (images, state, task, action chunk).

The action chunk for a frame at time t holds the dataset's ``action`` (TCP pose + gripper) at
t + k · period for k = 0 … H_a − 1, interpolated from the 50 Hz frames (positions and gripper linearly,
quaternions by normalised linear interpolation after hemisphere alignment — exact enough at 20 ms
spacing); steps past the episode end repeat its last action and are flagged in ``action_is_pad`` as
lerobot's ``delta_timestamps`` does.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fp2.datasets import DatasetError, EpisodeArrays, load_episode_arrays, open_dataset


@dataclass(frozen=True)
class LoadedDataset:
    """One local LeRobotDataset: its low-dim episodes and a per-frame image cache (uint8, (N, 3, H, W))."""

    root: Path
    episodes: list[EpisodeArrays]
    images: dict[str, torch.Tensor]
    frame_offset: list[int]  # global frame index of each episode's first frame
    fps: float


def load_dataset(
    root: str | os.PathLike[str], cameras: Sequence[str], *, with_images: bool = True
) -> LoadedDataset:
    """Read a dataset; ``cameras`` must exist as ``observation.images.<cam>`` (a clear error otherwise)."""
    ds = open_dataset(root)
    for cam in cameras:
        key = f"observation.images.{cam}"
        if with_images and key not in ds.meta.features:
            have = [k for k in ds.meta.features if k.startswith("observation.images.")]
            raise DatasetError(f"dataset {root}: no camera {key!r} for this backend (has {have})")
    for key in ("observation.state", "action"):
        if key not in ds.meta.features:
            raise DatasetError(f"dataset {root}: no {key!r} feature")
    episodes = load_episode_arrays(ds)
    images: dict[str, torch.Tensor] = {}
    if with_images:
        for cam in cameras:
            key = f"observation.images.{cam}"
            images[cam] = _camera_frames(ds, key)
    offsets, total = [], 0
    for ep in episodes:
        offsets.append(total)
        total += ep.length
    return LoadedDataset(Path(root), episodes, images, offsets, float(ds.fps))


def _camera_frames(ds: Any, key: str) -> torch.Tensor:
    """Every frame of camera ``key`` as ``(N, 3, H, W)`` uint8. PNG-backed images are decoded straight to
    uint8 (no float round trip: ~1.7× faster); video-backed ones go through lerobot's decoder."""
    if ds.meta.features[key].get("dtype") == "image":
        column = ds.hf_dataset.with_format(None).select_columns([key])
        blocks = []
        for start in range(0, len(column), 512):
            pixels = np.stack([np.asarray(img.convert("RGB")) for img in column[start : start + 512][key]])
            blocks.append(torch.from_numpy(pixels).permute(0, 3, 1, 2))
        return torch.cat(blocks).contiguous()
    column = ds.hf_dataset.select_columns([key])
    frames = []
    for start in range(0, len(column), 512):
        block = column[start : start + 512][key]
        frames.append(torch.stack([(img * 255).round().to(torch.uint8) for img in block]))
    return torch.cat(frames)


def interpolate_actions(
    actions: np.ndarray, times_s: np.ndarray, fps: float
) -> tuple[np.ndarray, np.ndarray]:
    """Actions (T, 8) at ``fps`` → values at ``times_s`` (K,) after the episode start, and a pad mask."""
    t_idx = np.asarray(times_s) * fps
    last = len(actions) - 1
    pad = t_idx > last + 1e-6
    t_idx = np.clip(t_idx, 0, last)
    lo = np.floor(t_idx).astype(int)
    hi = np.minimum(lo + 1, last)
    w = (t_idx - lo)[:, None]
    a_lo, a_hi = actions[lo].astype(np.float64), actions[hi].astype(np.float64)
    q_hi = a_hi[:, 3:7] * np.sign(np.sum(a_lo[:, 3:7] * a_hi[:, 3:7], axis=1, keepdims=True) + 1e-12)
    out = (1 - w) * a_lo + w * a_hi
    q = (1 - w) * a_lo[:, 3:7] + w * q_hi
    out[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return out.astype(np.float32), pad


class ChunkDataset(torch.utils.data.Dataset):
    """Frames of one or more datasets as backend batches: ``observation.images.<cam>`` (3, H, W) float in
    [0, 1], ``observation.state`` (8,), ``task``, ``action`` (H_a, 8), ``action_is_pad`` (H_a,),
    ``timestamp`` (s since the episode started) and, when present, ``observation.wrench`` (6,). ``stride``
    subsamples frames (e.g. 25 = the 2 Hz RFM rate)."""

    def __init__(
        self,
        datasets: Sequence[LoadedDataset],
        *,
        cameras: Sequence[str],
        chunk_length: int,
        action_period_s: float,
        stride: int = 1,
        episodes: Sequence[tuple[int, int]] | None = None,
        clip_offsets_s: Sequence[float] | None = None,
    ) -> None:
        self.datasets = list(datasets)
        self.cameras = tuple(cameras)
        self.chunk_length = chunk_length
        self.action_period_s = action_period_s
        self.clip_offsets_s = None if clip_offsets_s is None else tuple(clip_offsets_s)
        pairs = (
            episodes
            if episodes is not None
            else [(d, e) for d, ds in enumerate(datasets) for e in range(len(ds.episodes))]
        )
        self.index: list[tuple[int, int, int]] = [
            (d, e, t) for d, e in pairs for t in range(0, self.datasets[d].episodes[e].length, stride)
        ]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict[str, Any]:
        d, e, t = self.index[i]
        ds = self.datasets[d]
        ep = ds.episodes[e]
        times = t / ds.fps + np.arange(self.chunk_length) * self.action_period_s
        chunk, pad = interpolate_actions(ep["action"], times, ds.fps)
        sample: dict[str, Any] = {
            "observation.state": torch.from_numpy(ep["observation.state"][t]),
            "action": torch.from_numpy(chunk),
            "action_is_pad": torch.from_numpy(pad),
            "timestamp": torch.tensor(t / ds.fps, dtype=torch.float32),
            "task": ep.task,
        }
        if "observation.wrench" in ep.arrays:
            sample["observation.wrench"] = torch.from_numpy(ep["observation.wrench"][t])
        frames = [t]
        if self.clip_offsets_s is not None:  # a clip of current + future frames (nearest 50 Hz frame)
            frames = [min(ep.length - 1, t + round(o * ds.fps)) for o in self.clip_offsets_s]
        for cam in self.cameras:
            imgs = ds.images[cam][[ds.frame_offset[e] + f for f in frames]].float() / 255.0
            sample[f"observation.images.{cam}"] = imgs if self.clip_offsets_s is not None else imgs[0]
        return sample


def oversample_moving_frames(
    data: ChunkDataset, *, scale_m: float = 0.004, max_repeat: int = 8
) -> ChunkDataset:
    """Repeat frames whose chunk moves: ``1 + min(max_repeat − 1, ⌊|Δp| / scale_m⌋)`` copies of each frame,
    with ``Δp`` the demonstrated TCP displacement (m) from the frame's state to its chunk's last target.

    Demos spend most frames holding or creeping (settling, pressing, descending), so uniform sampling lets
    those dominate the loss while the few approach frames — the ones that must be read off the cameras
    (where is the hole from here?) — are seen too rarely to be learnt in a CPU-sized budget (measured in
    docs/results.md). In place; returns ``data``."""
    if max_repeat < 1 or scale_m <= 0:
        raise ValueError(f"oversample_moving_frames: expected max_repeat >= 1 and scale_m > 0, got "
                         f"{max_repeat}, {scale_m}")  # fmt: skip
    horizon_s = (data.chunk_length - 1) * data.action_period_s
    copies: dict[tuple[int, int], np.ndarray] = {}  # per episode: copies of each of its frames
    for d, e in dict.fromkeys((d, e) for d, e, _ in data.index):
        ds = data.datasets[d]
        ep = ds.episodes[e]
        end, _ = interpolate_actions(ep["action"], np.arange(ep.length) / ds.fps + horizon_s, ds.fps)
        moved = np.linalg.norm(end[:, :3] - ep["observation.state"][:, :3], axis=1)
        copies[(d, e)] = 1 + np.minimum(max_repeat - 1, (moved / scale_m).astype(int))
    data.index = [(d, e, t) for d, e, t in data.index for _ in range(int(copies[(d, e)][t]))]
    return data


def split_episodes(
    episode_counts: Sequence[int], held_out_fraction: float, seed: int
) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """(train, held-out) lists of (dataset, episode) pairs for datasets with ``episode_counts[d]`` episodes;
    at least one held-out episode per dataset when it has two or more."""
    rng = np.random.default_rng(seed)
    train, held = [], []
    for d, count in enumerate(episode_counts):
        order = rng.permutation(count)
        n_held = 0 if len(order) < 2 else max(1, round(held_out_fraction * len(order)))
        held += [(d, int(e)) for e in order[:n_held]]
        train += [(d, int(e)) for e in order[n_held:]]
    return sorted(train), sorted(held)


def collate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in samples[0]:
        values = [s[key] for s in samples]
        out[key] = values if isinstance(values[0], str) else torch.stack(values)
    return out

"""Stage 0/1 data and reports: held-out chunk errors (mm, deg) and oversampling of moving frames."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from fp2.datasets import EpisodeArrays
from fp2.training.data import ChunkDataset, LoadedDataset, oversample_moving_frames
from fp2.training.rfm_diagnostics import chunk_errors, format_chunk_errors


def _samples(n: int, h: int) -> list[dict]:
    g = torch.Generator().manual_seed(0)
    out = []
    for _ in range(n):
        pos = torch.cumsum(0.01 * torch.randn(h, 3, generator=g), 0)
        quat = torch.tensor([1.0, 0.0, 0.0, 0.0]).expand(h, 4)
        pad = torch.zeros(h, dtype=torch.bool)
        pad[-1] = True  # the last step is past the episode end
        out.append({"action": torch.cat((pos, quat, torch.ones(h, 1)), -1), "action_is_pad": pad})
    return out


class _Shifted:
    """Predicts the demonstrated chunk moved ``dx_m`` along x and turned ``yaw_deg`` about z."""

    def __init__(self, h: int, dx_m: float, yaw_deg: float) -> None:
        self.chunk_length, self.dx, self.yaw = h, dx_m, math.radians(yaw_deg)

    def infer(self, batch: dict) -> SimpleNamespace:
        actions = batch["action"].clone()
        actions[..., 0] += self.dx
        actions[..., 3:7] = torch.tensor([math.cos(self.yaw / 2), 0.0, 0.0, math.sin(self.yaw / 2)])
        return SimpleNamespace(actions=actions)


def test_errors_are_measured_in_mm_and_degrees_per_chunk_step() -> None:
    h = 8
    report = chunk_errors(_Shifted(h, 0.002, 10.0), _samples(20, h), batch_size=7)
    # Every sample's last step is padding (past its episode's end): no step-H figure rather than a wrong one.
    assert report["samples"] == 20 and set(report) == {"samples", "step_1", "step_H/2"}
    for step in ("step_1", "step_H/2"):
        assert abs(report[step]["pos_mm_median"] - 2.0) < 1e-3
        assert abs(report[step]["pos_mm_p90"] - 2.0) < 1e-3
        assert abs(report[step]["rot_deg_median"] - 10.0) < 1e-2
    assert "2.0 mm" in format_chunk_errors(report)


def test_an_empty_held_out_set_reports_zero_samples() -> None:
    assert chunk_errors(_Shifted(4, 0.0, 0.0), []) == {"samples": 0}


def _episode(positions_m: np.ndarray) -> EpisodeArrays:
    n = len(positions_m)
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    pose = np.concatenate((positions_m, quat, np.ones((n, 1))), axis=1).astype(np.float32)
    return EpisodeArrays(0, {"observation.state": pose, "action": pose}, "insert the peg", 50.0)


def test_moving_frames_are_repeated_by_how_far_their_chunk_moves() -> None:
    # 20 frames moving 30 mm per second along x, then 30 frames standing still (50 Hz).
    x = np.concatenate((np.arange(20) * 0.0006, np.full(30, 19 * 0.0006)))
    ep = _episode(np.stack((x, np.zeros(50), np.zeros(50)), axis=1))
    ld = LoadedDataset(Path("."), [ep], {}, [0], 50.0)
    data = ChunkDataset([ld], cameras=(), chunk_length=11, action_period_s=0.1)  # a 1 s chunk
    oversample_moving_frames(data, scale_m=0.01, max_repeat=4)
    counts = Counter(t for _, _, t in data.index)
    assert counts[0] == 2  # its chunk ends 11.4 mm further on (19 frames × 0.6 mm): one extra copy
    assert all(counts[t] == 1 for t in range(20, 50))  # standing still: once
    assert sorted(counts) == list(range(50))  # nothing dropped
    with pytest.raises(ValueError, match="max_repeat"):
        oversample_moving_frames(data, max_repeat=0)

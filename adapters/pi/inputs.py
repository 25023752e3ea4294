"""FP2 batches → the lerobot frames π0 / π0.5's processors take; fake batches for tests and ``fp2 inspect``.

A batch (see :mod:`fp2.backend`) holds ``observation.images.<cam>`` ``(B, 3, H, W)`` in [0, 1] (or
uint8), ``observation.state`` ``(B, 8)`` TCP pose + gripper, ``task`` (B strings) and, for training,
``action`` ``(B, H, 8)`` with optional ``action_is_pad`` ``(B, H)``. Images of another size are resized
with padding by lerobot itself (``resize_with_pad_torch``).
"""

from __future__ import annotations

from typing import Any

import torch

from fp2 import batch as batch_io
from fp2.backend import Batch
from fp2.batch import BatchError
from fp2_adapters.pi.action_space import (
    ACTION_KEY,
    POSE_DIM,
    STATE_KEY,
    fake_chunk,
    fake_state,
    image_key,
)

FAKE_TASKS = ("insert the peg", "flip the box", "wipe the curve", "insert the ev charger")
_WRENCH_SCALE = (5.0, 5.0, 5.0, 0.5, 0.5, 0.5)  # N, N·m


def lerobot_frame(
    batch: Batch, cameras: tuple[str, ...], backend: str
) -> tuple[dict[str, Any], torch.Tensor]:
    """Validated frame for lerobot's pre-processor (float images in [0, 1], float state, B task strings)
    and the ``(B, 8)`` state; errors (:class:`~fp2.batch.BatchError`) name ``backend`` (e.g. ``"pi05"``)."""
    state = batch_io.tcp_state(batch, backend=backend)
    b = state.shape[0]
    frame: dict[str, Any] = {STATE_KEY: state}
    for cam in cameras:
        frame[image_key(cam)] = batch_io.unit_float(batch_io.camera_image(batch, cam, b, backend=backend))
    frame["task"] = batch_io.instructions(batch, b, backend=backend)
    return frame, state


def action_targets(
    batch: Batch, batch_size: int, chunk_size: int, backend: str
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(action (B, chunk_size, 8), is_pad (B, chunk_size) bool)`` from ``action (B, H ≤ chunk_size, 8)``.

    Steps past H repeat the last action (what LeRobotDataset does at an episode's end) and are padding;
    ``action_is_pad (B, H)``, when given, marks more.
    """
    b, where = batch_size, f"{backend} backend"
    expected = f"(B, H<={chunk_size}, 8) absolute TCP targets + gripper"
    action = batch_io.tensor(batch, ACTION_KEY, expected, backend=backend)
    if action.ndim != 3 or action.shape[0] != b or action.shape[2] != POSE_DIM or not action.shape[1] > 0:
        raise BatchError(f"{where}: 'action' must be ({b}, H<={chunk_size}, 8), got {tuple(action.shape)}")
    h = action.shape[1]
    if h > chunk_size:
        raise BatchError(f"{where}: 'action' has {h} steps, the model predicts chunk_size={chunk_size}")
    pad = torch.zeros(b, chunk_size, dtype=torch.bool)
    pad[:, h:] = True
    if "action_is_pad" in batch:
        given = batch_io.tensor(batch, "action_is_pad", f"({b}, {h}) bool", backend=backend)
        if given.shape != (b, h):
            raise BatchError(f"{where}: 'action_is_pad' must be ({b}, {h}), got {tuple(given.shape)}")
        pad[:, :h] = given.bool().cpu()
    last = action[:, -1:].expand(b, chunk_size - h, POSE_DIM)
    return torch.cat((action.float(), last.float()), dim=1), pad


def fake_batch(
    batch_size: int,
    cameras: tuple[str, ...],
    image_resolution: tuple[int, int],
    chunk_size: int | None,
    seed: int,
) -> dict[str, Any]:
    """Random images, a plausible TCP state, a wrench (π does not read it; FP2's later stages do),
    instructions; with ``chunk_size`` a smooth ``(B, chunk_size, 8)`` target chunk and ``action_is_pad``."""
    g = torch.Generator().manual_seed(seed)
    h, w = image_resolution
    batch: dict[str, Any] = {image_key(cam): torch.rand(batch_size, 3, h, w, generator=g) for cam in cameras}
    state = fake_state(batch_size, g)
    batch[STATE_KEY] = state
    batch["observation.wrench"] = torch.randn(batch_size, 6, generator=g) * torch.tensor(_WRENCH_SCALE)
    picks = torch.randint(len(FAKE_TASKS), (batch_size,), generator=g)
    batch["task"] = [FAKE_TASKS[int(i)] for i in picks]
    if chunk_size is not None:
        batch[ACTION_KEY] = fake_chunk(state, chunk_size, g)
        batch["action_is_pad"] = torch.zeros(batch_size, chunk_size, dtype=torch.bool)
    return batch

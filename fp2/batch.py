"""Validated access to the keys of an FP2 batch (the lerobot conventions of :mod:`fp2.backend`).

For adapters: every accessor names the backend, the key and the expected shape when a batch is wrong.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch


class BatchError(ValueError):
    """A batch lacks a key or has the wrong shape; the message names the backend, the key and the shape."""


def tensor(batch: Mapping[str, Any], key: str, expected: str, *, backend: str) -> torch.Tensor:
    if not isinstance(batch, Mapping):
        raise BatchError(
            f"{backend} backend: batch must be a mapping of lerobot keys, not {type(batch).__name__}"
        )
    if key not in batch:
        raise BatchError(
            f"{backend} backend: batch is missing {key!r} (expected {expected}); got keys {sorted(batch)}"
        )
    value = batch[key]
    if not isinstance(value, torch.Tensor):
        raise BatchError(
            f"{backend} backend: {key!r} must be a torch.Tensor {expected}, got {type(value).__name__}"
        )
    return value


def tcp_state(batch: Mapping[str, Any], *, backend: str) -> torch.Tensor:
    """``observation.state`` as ``(B, 8)`` float32 (TCP pose + gripper)."""
    state = tensor(batch, "observation.state", "(B, 8) TCP pose + gripper", backend=backend)
    if state.ndim != 2 or state.shape[1] != 8:
        raise BatchError(f"{backend} backend: 'observation.state' must be (B, 8), got {tuple(state.shape)}")
    return state.float()


def instructions(batch: Mapping[str, Any], batch_size: int, *, backend: str) -> list[str]:
    """``task`` as ``batch_size`` strings (a single string is broadcast)."""
    if "task" not in batch:
        raise BatchError(f"{backend} backend: batch is missing 'task' ({batch_size} instruction strings)")
    task = batch["task"]
    texts = [task] * batch_size if isinstance(task, str) else list(task)
    if len(texts) != batch_size or not all(isinstance(t, str) for t in texts):
        raise BatchError(f"{backend} backend: 'task' must be a str or {batch_size} strings, got {task!r}")
    return texts


def camera_image(
    batch: Mapping[str, Any], cam: str, batch_size: int, *, backend: str, allow_clip: bool = False
) -> torch.Tensor:
    """``observation.images.<cam>`` as ``(B, 3, H, W)`` (or a ``(B, T, 3, H, W)`` clip if ``allow_clip``)."""
    key = f"observation.images.{cam}"
    b = batch_size
    expected = f"({b}, 3, H, W) or ({b}, T, 3, H, W)" if allow_clip else f"({b}, 3, H, W)"
    img = tensor(batch, key, f"{expected} float in [0, 1] or uint8", backend=backend)
    ok = img.ndim == 4 or (allow_clip and img.ndim == 5)
    if not ok or img.shape[0] != batch_size or img.shape[-3] != 3:
        raise BatchError(f"{backend} backend: {key!r} must be {expected} RGB, got {tuple(img.shape)}")
    return img


def unit_float(img: torch.Tensor) -> torch.Tensor:
    """An image as float in [0, 1]: uint8 is scaled by 1/255, a float image is taken as it is."""
    return img.float() / 255.0 if img.dtype == torch.uint8 else img.float()


def action_chunk(
    batch: Mapping[str, Any], batch_size: int, chunk_length: int, *, backend: str
) -> tuple[torch.Tensor, torch.Tensor]:
    """``action (B, H_a, 8)`` absolute TCP targets and the valid-step mask ``(B, H_a)`` (not padded)."""
    expected = f"({batch_size}, {chunk_length}, 8) absolute TCP pose targets + gripper"
    action = tensor(batch, "action", expected, backend=backend)
    if tuple(action.shape) != (batch_size, chunk_length, 8):
        raise BatchError(f"{backend} backend: 'action' must be {expected}, got {tuple(action.shape)}")
    valid = torch.ones(batch_size, chunk_length, dtype=torch.bool)
    if "action_is_pad" in batch:
        pad = tensor(batch, "action_is_pad", f"({batch_size}, {chunk_length}) bool", backend=backend)
        if tuple(pad.shape) != (batch_size, chunk_length):
            raise BatchError(
                f"{backend} backend: 'action_is_pad' must be ({batch_size}, {chunk_length}), "
                f"got {tuple(pad.shape)}"
            )
        valid = ~pad.cpu().bool()
    return action.float(), valid

"""A random FP2 batch with plausible TCP poses: what ``make_fake_batch`` returns for the toy RFM and the
adapters that share its pose-delta parameterisation (GR00T, LingBot-VA, FastWAM, LaWAM)."""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F

from fp2.backend import RFMBackend
from fp2_adapters.toy.pose_delta import delta_to_pose

_FAKE_TASKS = ("insert the peg", "flip the box", "wipe the curve", "insert the ev charger")


def fake_tcp_batch(
    backend: RFMBackend,
    image_size: int,
    batch_size: int,
    *,
    with_actions: bool = False,
    seed: int = 0,
    frames: int | None = None,
) -> dict[str, Any]:
    """A random batch for ``backend`` (its cameras and chunk length H_a): images ``(B, 3, S, S)``
    (``(B, frames, 3, S, S)`` clips if ``frames``; S = ``image_size``), a plausible TCP state ``(B, 8)``, a
    wrench ``(B, 6)`` (N, N·m), instructions; optionally a smooth absolute chunk ``action (B, H_a, 8)`` with
    ``action_is_pad (B, H_a)``."""
    g = torch.Generator().manual_seed(seed)
    b, h, cameras = batch_size, backend.chunk_length, backend.camera_names
    position = torch.tensor([0.5, 0.0, 0.3]) + 0.1 * torch.randn(b, 3, generator=g)
    quat = F.normalize(torch.randn(b, 4, generator=g), dim=-1)
    quat = torch.where(quat[:, :1] < 0, -quat, quat)
    state = torch.cat((position, quat, torch.rand(b, 1, generator=g)), dim=-1)
    shape = (b, 3, image_size, image_size) if frames is None else (b, frames, 3, image_size, image_size)
    batch: dict[str, Any] = {f"observation.images.{cam}": torch.rand(shape, generator=g) for cam in cameras}
    batch["observation.state"] = state
    batch["observation.wrench"] = torch.randn(b, 6, generator=g) * torch.tensor(
        [5.0, 5.0, 5.0, 0.5, 0.5, 0.5]
    )
    batch["task"] = [_FAKE_TASKS[int(i)] for i in torch.randint(len(_FAKE_TASKS), (b,), generator=g)]
    if with_actions:
        d_pos = torch.cumsum(0.005 * torch.randn(b, h, 3, generator=g), dim=1)
        d_rot = torch.cumsum(0.02 * torch.randn(b, h, 3, generator=g), dim=1)
        gripper = (state[:, None, 7] + torch.cumsum(0.05 * torch.randn(b, h, generator=g), 1)).clamp(0, 1)
        batch["action"] = delta_to_pose(state, torch.cat((d_pos, d_rot), dim=-1), gripper)
        batch["action_is_pad"] = torch.zeros(b, h, dtype=torch.bool)
    return batch

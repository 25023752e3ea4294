"""The toy RFM's image encoders: conv keypoints (the default) and ViT-style patches (the original).

:class:`KeypointEncoder` is the visuomotor-imitation workhorse (robomimic, diffusion policy): a small conv
stack, a 1×1 conv to ``K`` heat maps, and a spatial soft-argmax that turns each into an expected image
position ``(u, v) ∈ [-1, 1]²``. Positions are what the policy must read off the cameras (where the hole is
relative to the peg in the wrist view), and a soft-argmax gives them to sub-cell precision from the first
step, where patch tokens learnt from scratch need far more data than a few dozen demos. Each keypoint
becomes one token (its position code + a learned per-keypoint embedding + the feature under it), and a
coarse ``grid × grid`` average of the feature map adds appearance tokens, so the contextual tokens ψ
compresses stay a ``(B, S, D)`` sequence with both geometry and appearance in it.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def _group_norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(math.gcd(8, channels), channels)


def spatial_soft_argmax(logits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``logits (B, K, h, w)`` → expected positions ``(B, K, 2)`` (u right, v down, cell centres spanning
    [-1, 1]) and the softmax weights ``(B, K, h·w)``."""
    h, w = logits.shape[-2:]
    weights = logits.flatten(2).softmax(dim=-1)
    v, u = torch.meshgrid(
        torch.linspace(-1.0, 1.0, h, device=logits.device),
        torch.linspace(-1.0, 1.0, w, device=logits.device),
        indexing="ij",
    )
    coords = torch.stack((u.flatten(), v.flatten()), dim=-1)  # (h·w, 2)
    return weights @ coords, weights


class KeypointEncoder(nn.Module):
    """``(B, 3, H, W)`` in [0, 1] → ``(B, K + grid², D)`` tokens: K soft-argmax keypoints, then the grid.

    The conv stack halves the resolution twice (H/4 feature map); ``temperature`` of the soft-argmax is
    learned (log-parameterised, started at 1).
    """

    def __init__(self, dim: int, channels: int, num_keypoints: int, grid: int) -> None:
        super().__init__()
        c = channels
        self.convs = nn.Sequential(
            nn.Conv2d(3, c, 5, stride=2, padding=2),
            _group_norm(c),
            nn.GELU(),
            nn.Conv2d(c, 2 * c, 3, stride=2, padding=1),
            _group_norm(2 * c),
            nn.GELU(),
            nn.Conv2d(2 * c, 2 * c, 3, padding=1),
        )
        self.heatmap = nn.Conv2d(2 * c, num_keypoints, 1)
        self.log_temperature = nn.Parameter(torch.zeros(()))
        self.grid = grid
        self.keypoint_pos = nn.Linear(2, dim)
        self.keypoint_feature = nn.Linear(2 * c, dim)
        self.keypoint_id = nn.Parameter(torch.zeros(num_keypoints, dim))
        self.grid_embed = nn.Linear(2 * c, dim)
        self.grid_pos = nn.Parameter(torch.zeros(grid * grid, dim))
        nn.init.normal_(self.keypoint_id, std=0.02)
        nn.init.normal_(self.grid_pos, std=0.02)

    def keypoints(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Feature map ``(B, C, h, w)``, keypoint positions ``(B, K, 2)`` (u right, v down, in [-1, 1]) and
        their softmax weights ``(B, K, h·w)``."""
        feat = self.convs(images * 2.0 - 1.0)
        positions, weights = spatial_soft_argmax(self.heatmap(feat) / self.log_temperature.exp())
        return feat, positions, weights

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        feat, positions, weights = self.keypoints(images)
        flat = feat.flatten(2).transpose(1, 2)  # (B, h·w, C)
        under = weights @ flat  # (B, K, C): the features the keypoints sit on
        kp_tokens = self.keypoint_pos(positions) + self.keypoint_feature(under) + self.keypoint_id
        grid = F.adaptive_avg_pool2d(feat, self.grid).flatten(2).transpose(1, 2)
        return torch.cat((kp_tokens, self.grid_embed(grid) + self.grid_pos), dim=1)


class PatchEmbed(nn.Module):
    """Two strided convs (patch/2 then 2): ``(B, 3, H, W)`` in [0, 1] → ``(B, (H/p)·(W/p), D)`` tokens."""

    def __init__(self, patch_size: int, dim: int) -> None:
        super().__init__()
        half = patch_size // 2
        self.stem = nn.Conv2d(3, dim // 2, kernel_size=half, stride=half)
        self.proj = nn.Conv2d(dim // 2, dim, kernel_size=2, stride=2)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = self.proj(F.gelu(self.stem(images * 2.0 - 1.0)))
        return x.flatten(2).transpose(1, 2)


def sincos_grid(side: int, dim: int) -> torch.Tensor:
    """``(side², dim)`` 2-D sine-cosine position code (half the channels for rows, half for columns)."""
    quarter = dim // 4
    freq = 1.0 / (100.0 ** (torch.arange(quarter, dtype=torch.float32) / max(quarter, 1)))
    coords = torch.arange(side, dtype=torch.float32)
    rows, cols = torch.meshgrid(coords, coords, indexing="ij")
    parts = []
    for c in (rows.flatten(), cols.flatten()):
        angle = c[:, None] * freq[None, :]
        parts += [angle.sin(), angle.cos()]
    code = torch.cat(parts, dim=1)
    return F.pad(code, (0, dim - code.shape[1]))


def random_shift(images: torch.Tensor, pad_px: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """DrQ augmentation: replicate-pad ``(N, 3, H, W)`` by ``pad_px``, crop back at a random offset each."""
    if pad_px <= 0:
        return images
    n, _, h, w = images.shape
    padded = F.pad(images, (pad_px,) * 4, mode="replicate")
    dx = torch.randint(0, 2 * pad_px + 1, (n,), generator=generator)
    dy = torch.randint(0, 2 * pad_px + 1, (n,), generator=generator)
    rows = (dy[:, None] + torch.arange(h)[None, :]).to(images.device)  # (N, H)
    cols = (dx[:, None] + torch.arange(w)[None, :]).to(images.device)  # (N, W)
    idx = torch.arange(n, device=images.device)[:, None, None]
    out = padded.permute(0, 2, 3, 1)[idx, rows[:, :, None], cols[:, None, :]]  # (N, H, W, 3)
    return out.permute(0, 3, 1, 2).contiguous()

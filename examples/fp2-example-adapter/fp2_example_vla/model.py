"""Stand-in for *your* model: replace this module with your own policy (and its config).

What FP2 needs from it: one pass that yields hidden tokens (the contextual tokens) and an action chunk
decoded from them. Most VLAs already compute both; expose them instead of discarding the hidden states.
Its attention layers name their projections ``q_proj``/``k_proj``/``v_proj``/``o_proj`` (``nn.Linear``), so
LoRA (stage 1, ``lora_targets`` in backend.py) adapts the token encoder itself, not only the action head.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

POSE_DIM = 8
"""State and action vectors: TCP position (m), quaternion (w, x, y, z), gripper (FP2's layout)."""


@dataclass(frozen=True)
class ExampleVlaConfig:
    """Everything that fixes the model's shape (saved with its weights); change width and depth here."""

    camera: str = "global"
    image_size: int = 32  # pixels, square; images are resized to it
    patch: int = 8
    dim: int = 64  # D, the token width
    depth: int = 2  # encoder blocks
    heads: int = 4
    chunk_length: int = 8  # H_a
    action_period_s: float = 1 / 15

    def __post_init__(self) -> None:
        if self.dim % self.heads:
            raise ValueError(f"ExampleVlaConfig: dim={self.dim} must be a multiple of heads={self.heads}")
        if self.image_size % self.patch:
            raise ValueError(
                f"ExampleVlaConfig: image_size={self.image_size} must be a multiple of patch={self.patch}"
            )


def tiny_config(config: ExampleVlaConfig | None = None) -> ExampleVlaConfig:
    """``config`` (default: the defaults above) scaled down for tests and ``--tiny`` (what ``fp2 pipeline``
    builds without a base): half the width and depth, 2 heads, images of two patches a side."""
    c = config if config is not None else ExampleVlaConfig()
    return dataclasses.replace(
        c, image_size=2 * c.patch, dim=2 * max(4, c.dim // 4), depth=max(1, c.depth // 2), heads=2
    )


class Attention(nn.Module):
    """Multi-head attention with separate q/k/v/o linears (what LoRA wraps)."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.q_proj = nn.Linear(dim, dim)
        self.k_proj = nn.Linear(dim, dim)
        self.v_proj = nn.Linear(dim, dim)
        self.o_proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, context: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``x (B, L, D)`` attends to ``context (B, S, D)`` where ``mask (B, S)`` is True."""
        b = x.shape[0]

        def split(t: torch.Tensor) -> torch.Tensor:
            return t.reshape(b, t.shape[1], self.heads, -1).transpose(1, 2)

        q, k, v = split(self.q_proj(x)), split(self.k_proj(context)), split(self.v_proj(context))
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask[:, None, None, :])
        return self.o_proj(out.transpose(1, 2).reshape(b, x.shape[1], -1))


class Block(nn.Module):
    """Pre-norm transformer block: self-attention + MLP."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = Attention(dim, heads)
        self.norm2 = nn.LayerNorm(dim)
        self.fc1 = nn.Linear(dim, 2 * dim)
        self.fc2 = nn.Linear(2 * dim, dim)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        h = self.norm1(x)
        x = x + self.attn(h, h, mask)
        return x + self.fc2(F.gelu(self.fc1(self.norm2(x))))


class ExampleVlaModel(nn.Module):
    """A small image + state token encoder with an action decoder.

    encode: images (B, 3, H, W) in [0, 1] and state (B, P) -> tokens (B, S, D), mask (B, S)
    decode_actions: tokens, mask, state -> action chunk (B, H_a, A) (a residual on the state, unit
    quaternions), action latent (B, H_a, D)
    """

    def __init__(self, config: ExampleVlaConfig) -> None:
        super().__init__()
        c = self.config = config
        self.patch_embed = nn.Conv2d(3, c.dim, kernel_size=c.patch, stride=c.patch)
        num_patches = (c.image_size // c.patch) ** 2
        self.pos = nn.Parameter(torch.randn(1, num_patches + 1, c.dim) * 0.02)
        self.state_proj = nn.Linear(POSE_DIM, c.dim)
        self.blocks = nn.ModuleList(Block(c.dim, c.heads) for _ in range(c.depth))
        self.norm = nn.LayerNorm(c.dim)
        self.action_queries = nn.Parameter(torch.randn(1, c.chunk_length, c.dim) * 0.02)
        self.action_attn = Attention(c.dim, c.heads)
        self.action_out = nn.Linear(c.dim, POSE_DIM)

    def encode(self, images: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        patches = self.patch_embed(images).flatten(2).transpose(1, 2)
        tokens = torch.cat([patches, self.state_proj(state)[:, None]], dim=1) + self.pos
        mask = torch.ones(tokens.shape[:2], dtype=torch.bool, device=tokens.device)
        for block in self.blocks:
            tokens = block(tokens, mask)
        return self.norm(tokens), mask

    def decode_actions(
        self, tokens: torch.Tensor, mask: torch.Tensor, state: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        queries = self.action_queries.expand(tokens.shape[0], -1, -1)
        latent = self.action_attn(queries, tokens, mask)
        actions = state[:, None, :] + 0.1 * self.action_out(latent)
        quat = F.normalize(actions[..., 3:7], dim=-1)
        gripper = actions[..., 7:].clamp(0.0, 1.0)
        return torch.cat([actions[..., :3], quat, gripper], dim=-1), latent

"""ToyVLA: a small vision-language-action transformer with an action-query head.

Inputs become one token sequence (vision tokens of every camera — conv keypoints or ViT patches, see
:mod:`fp2_adapters.toy.vision` — a proprio token, an optional wrench
token, instruction tokens), a pre-norm Transformer encoder turns it into the contextual tokens
``(B, S, D)`` FP2 compresses, and ``H_a`` learned action queries cross-attend to those tokens to give
the action-expert latent ``(B, H_a, D)`` and the chunk. Every attention/MLP linear has a stable
name (``q_proj``, ``k_proj``, ``v_proj``, ``o_proj``, ``fc1``, ``fc2``) so peft's LoRA can wrap it;
``nn.MultiheadAttention``'s packed ``in_proj`` could not be.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from fp2_adapters.toy.config import ToyRFMConfig
from fp2_adapters.toy.pose_delta import POSE_DELTA_DIM, delta_to_pose, pose_to_delta
from fp2_adapters.toy.vision import KeypointEncoder, PatchEmbed, random_shift, sincos_grid

WRENCH_DIM = 6
# Normaliser defaults before data statistics are set: ~2 cm / ~0.1 rad per chunk step, 10 N / 1 N·m.
_DEFAULT_DELTA_STD = (0.02, 0.02, 0.02, 0.1, 0.1, 0.1)
_DEFAULT_WRENCH_STD = (10.0, 10.0, 10.0, 1.0, 1.0, 1.0)


class Attention(nn.Module):
    """Multi-head (self- or cross-) attention with separate ``q/k/v/o_proj`` linears."""

    def __init__(self, dim: int, num_heads: int, dropout: float) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.dropout = dropout
        self.q_proj = nn.Linear(dim, dim)
        self.k_proj = nn.Linear(dim, dim)
        self.v_proj = nn.Linear(dim, dim)
        self.o_proj = nn.Linear(dim, dim)

    def _heads(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        return x.view(b, n, self.num_heads, d // self.num_heads).transpose(1, 2)

    def forward(self, x: torch.Tensor, context: torch.Tensor, key_mask: torch.Tensor | None) -> torch.Tensor:
        """``x (B, N, D)`` attends to ``context (B, S, D)``; False in ``key_mask (B, S)`` hides a key."""
        q = self._heads(self.q_proj(x))
        k, v = self._heads(self.k_proj(context)), self._heads(self.v_proj(context))
        mask = None if key_mask is None else key_mask[:, None, None, :]
        p = self.dropout if self.training else 0.0
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=p)
        return self.o_proj(out.transpose(1, 2).reshape(x.shape))


class MLP(nn.Module):
    def __init__(self, dim: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.drop(self.fc2(F.gelu(self.fc1(x))))


class EncoderBlock(nn.Module):
    """Pre-norm self-attention + MLP with residuals."""

    def __init__(self, dim: int, num_heads: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = Attention(dim, num_heads, dropout)
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = MLP(dim, hidden, dropout)

    def forward(self, x: torch.Tensor, key_mask: torch.Tensor) -> torch.Tensor:
        h = self.norm1(x)
        x = x + self.attn(h, h, key_mask)
        return x + self.mlp(self.norm2(x))


class ActionBlock(nn.Module):
    """Action queries: self-attention among the H_a steps, cross-attention to the context, MLP."""

    def __init__(self, dim: int, num_heads: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.norm_self = nn.LayerNorm(dim)
        self.self_attn = Attention(dim, num_heads, dropout)
        self.norm_cross = nn.LayerNorm(dim)
        self.norm_context = nn.LayerNorm(dim)
        self.cross_attn = Attention(dim, num_heads, dropout)
        self.norm_mlp = nn.LayerNorm(dim)
        self.mlp = MLP(dim, hidden, dropout)

    def forward(self, q: torch.Tensor, context: torch.Tensor, key_mask: torch.Tensor) -> torch.Tensor:
        h = self.norm_self(q)
        q = q + self.self_attn(h, h, None)
        q = q + self.cross_attn(self.norm_cross(q), self.norm_context(context), key_mask)
        return q + self.mlp(self.norm_mlp(q))


@dataclass(frozen=True)
class ToyVLAOutput:
    """One forward pass.

    Attributes:
        tokens: ``(B, S, D)`` contextual tokens (encoder output after its final norm).
        token_mask: ``(B, S)`` bool, False for instruction padding.
        action_latent: ``(B, H_a, D)`` action-query features the chunk is read from.
        delta_normalized: ``(B, H_a, 6)`` predicted pose deltas in normalised units.
        gripper_logit: ``(B, H_a)`` gripper opening logit (sigmoid → [0, 1]).
        actions: ``(B, H_a, 8)`` absolute TCP targets + gripper (TCP_POSE_QUAT_GRIPPER).
    """

    tokens: torch.Tensor
    token_mask: torch.Tensor
    action_latent: torch.Tensor
    delta_normalized: torch.Tensor
    gripper_logit: torch.Tensor
    actions: torch.Tensor


class ToyVLA(nn.Module):
    """See the module docstring. Normalisation statistics are non-persistent buffers: they travel in
    ``stats.safetensors`` (:meth:`stats` / :meth:`set_normalization`), not in the weights."""

    def __init__(self, config: ToyRFMConfig) -> None:
        super().__init__()
        self.config = config
        d, c = config.d_model, config
        hidden = round(d * c.mlp_ratio)
        if c.image_encoder == "keypoints":
            self.vision: nn.Module = KeypointEncoder(d, c.conv_channels, c.num_keypoints, c.feature_grid)
            self.patch_pos = None
        else:
            self.vision = PatchEmbed(c.patch_size, d)
            self.patch_pos = nn.Parameter(torch.zeros(c.patches_per_camera, d))
        self.camera_embed = nn.Parameter(torch.zeros(len(c.cameras), d))
        self.state_embed = nn.Linear(c.state_dim, d)
        self.wrench_embed = nn.Linear(WRENCH_DIM, d) if c.wrench_token else None
        self.instruction_embed = nn.Embedding(c.vocab_size, d)
        self.instruction_pos = nn.Parameter(torch.zeros(c.max_instruction_tokens, d))
        self.encoder = nn.ModuleList(
            EncoderBlock(d, c.num_heads, hidden, c.dropout) for _ in range(c.num_layers)
        )
        self.encoder_norm = nn.LayerNorm(d)
        self.action_queries = nn.Parameter(torch.zeros(c.chunk_length, d))
        self.action_blocks = nn.ModuleList(
            ActionBlock(d, c.num_heads, hidden, c.dropout) for _ in range(c.action_head_layers)
        )
        self.action_norm = nn.LayerNorm(d)
        self.action_out = nn.Linear(d, POSE_DELTA_DIM + 1)

        self.register_buffer("state_mean", torch.zeros(c.state_dim), persistent=False)
        self.register_buffer("state_std", torch.ones(c.state_dim), persistent=False)
        self.register_buffer("delta_mean", torch.zeros(c.chunk_length, POSE_DELTA_DIM), persistent=False)
        self.register_buffer(
            "delta_std", torch.tensor(_DEFAULT_DELTA_STD).expand(c.chunk_length, -1).clone(), persistent=False
        )
        if c.wrench_token:
            self.register_buffer("wrench_mean", torch.zeros(WRENCH_DIM), persistent=False)
            self.register_buffer("wrench_std", torch.tensor(_DEFAULT_WRENCH_STD), persistent=False)
        self.num_forward_calls = 0
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, (nn.Linear, nn.Embedding)):
                nn.init.normal_(m.weight, std=0.02)
                if isinstance(m, nn.Linear) and m.bias is not None:
                    nn.init.zeros_(m.bias)
        for p in (self.camera_embed, self.instruction_pos, self.action_queries):
            nn.init.normal_(p, std=0.02)
        # Learned, but started from a 2-D sin-cos grid: where a patch is must be legible from step 0 for the
        # action queries to localise objects on small data.
        if self.patch_pos is not None:
            side = self.config.image_size // self.config.patch_size
            with torch.no_grad():
                self.patch_pos.copy_(sincos_grid(side, self.config.d_model))

    # --- normalisation ------------------------------------------------------------------------
    def stats(self) -> dict[str, torch.Tensor]:
        """The normaliser buffers by name (what ``stats.safetensors`` holds)."""
        return {name: buf for name, buf in self.named_buffers() if name.endswith(("_mean", "_std"))}

    @torch.no_grad()
    def set_normalization(self, **stats: torch.Tensor) -> None:
        """Set any of ``state_mean/std (8,)``, ``delta_mean/std (6,)|(H_a, 6)``, ``wrench_mean/std (6,)``."""
        own = self.stats()
        for name, value in stats.items():
            if name not in own:
                raise ValueError(
                    f"ToyVLA.set_normalization: unknown statistic {name!r}; expected one of {sorted(own)}"
                )
            value = torch.as_tensor(value, dtype=own[name].dtype, device=own[name].device)
            try:
                value = value.expand_as(own[name])
            except RuntimeError as e:
                raise ValueError(
                    f"ToyVLA.set_normalization: {name} has shape {tuple(value.shape)}, "
                    f"expected {tuple(own[name].shape)}"
                ) from e
            if name.endswith("_std") and not bool((value > 0).all()):
                raise ValueError(f"ToyVLA.set_normalization: {name} must be > 0 everywhere")
            own[name].copy_(value)

    def _augment(self, images: torch.Tensor) -> torch.Tensor:
        """Random shift (training only) of ``shift_cameras``; ``images (B, N_cam, 3, H, W)``."""
        out = list(images.unbind(1))
        for i, cam in enumerate(self.config.cameras):
            if cam in self.config.shift_cameras:
                out[i] = random_shift(out[i], self.config.shift_px)
        return torch.stack(out, dim=1)

    # --- forward ------------------------------------------------------------------------------
    def encode_target(self, state: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Absolute ``action (B, H_a, 8)`` → normalised deltas ``(B, H_a, 6)`` and gripper ``(B, H_a)``."""
        delta, gripper = pose_to_delta(state, action)
        return (delta - self.delta_mean) / self.delta_std, gripper

    def forward(
        self,
        images: torch.Tensor,
        state: torch.Tensor,
        instruction_ids: torch.Tensor,
        instruction_mask: torch.Tensor,
        wrench: torch.Tensor | None = None,
    ) -> ToyVLAOutput:
        """``images (B, N_cam, 3, H, W)`` in [0, 1] at ``image_size``, ``state (B, 8)``, ``instruction_ids /
        instruction_mask (B, L)``, ``wrench (B, 6)`` (N, N·m; only with ``wrench_token``)."""
        self.num_forward_calls += 1
        b, n_cam = images.shape[:2]
        if self.training and self.config.shift_px > 0:
            images = self._augment(images)
        patches = self.vision(images.flatten(0, 1)).view(b, n_cam, -1, self.config.d_model)
        if self.patch_pos is not None:
            patches = patches + self.patch_pos
        patches = (patches + self.camera_embed[:, None, :]).flatten(1, 2)
        proprio = (state - self.state_mean) / self.state_std
        if not self.config.proprio_xy:
            proprio = torch.cat((torch.zeros_like(proprio[:, :2]), proprio[:, 2:]), dim=1)
        parts = [patches, self.state_embed(proprio)[:, None]]
        if self.wrench_embed is not None:
            if wrench is None:
                raise ValueError("ToyVLA: wrench_token=True needs a wrench (B, 6)")
            parts.append(self.wrench_embed((wrench - self.wrench_mean) / self.wrench_std)[:, None])
        parts.append(self.instruction_embed(instruction_ids) + self.instruction_pos)
        x = torch.cat(parts, dim=1)
        n_always_valid = x.shape[1] - instruction_ids.shape[1]
        mask = torch.cat((instruction_mask.new_ones(b, n_always_valid), instruction_mask.bool()), dim=1)
        for block in self.encoder:
            x = block(x, mask)
        tokens = self.encoder_norm(x)

        q = self.action_queries.expand(b, -1, -1)
        for block in self.action_blocks:
            q = block(q, tokens, mask)
        latent = self.action_norm(q)
        out = self.action_out(latent)
        delta_norm, gripper_logit = out[..., :POSE_DELTA_DIM], out[..., POSE_DELTA_DIM]
        delta = delta_norm * self.delta_std + self.delta_mean
        actions = delta_to_pose(state, delta, torch.sigmoid(gripper_logit))
        return ToyVLAOutput(tokens, mask, latent, delta_norm, gripper_logit, actions)

"""π_F, the 50 Hz force-control policy: context + (W, P) history → interaction frame Σ, mask S, wrench Ŵ.

One forward is a handful of ops on purpose (batch-1, one CPU thread, every 20 ms): normalise and
flatten the window, one concat, an MLP trunk, one fused head ``(6 + 6 + 6)`` and Gram–Schmidt.
The ``+regen`` variants add an iterative denoising head that re-generates a TCP pose chunk ``a_F``
(:mod:`fp2.force_policy.regen`; ablation and the Force-Policy-like baseline only).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from fp2.errors import FP2Error
from fp2.force_policy.config import ForcePolicyConfig
from fp2.force_policy.encoders import WristImageEncoder, build_context_encoder
from fp2.force_policy.normalization import NormalizationStats, proprio_features
from fp2.force_policy.regen import RegenDenoiser
from fp2.force_policy.rotation import rot6d_to_matrix

_HEAD_DIM = 18  # rot6d (6) | mask logits (6) | normalised wrench (6)
_IDENTITY_6D = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


class ForcePolicyCapabilityError(FP2Error, RuntimeError):
    """An output this variant does not produce was asked for (``regen_actions`` without a regen head)."""


@dataclass(frozen=True)
class ForcePolicyInputs:
    """What π_F reads at one 50 Hz tick. Which fields are required depends on the variant.

    Attributes:
        wrench_hist: ``(B, H, 6)`` raw wrench (fx, fy, fz N; tx, ty, tz Nm) in the TCP frame, oldest first.
        proprio_hist: ``(B, H, 8)`` TCP pose (x, y, z m, qw, qx, qy, qz) in the base frame + gripper.
            Regen variants need it even without (W, P) input: the chunk is anchored at the current pose.
        z: ``(B, z_dim)`` compressed RFM token (context ``"z"``).
        context_tokens: ``(B, S, D)`` RFM contextual tokens (context ``"avgpool"``) …
        context_mask: … with ``(B, S)`` bool, True where valid (None: all valid).
        action_latent: ``(B, L, D_a)`` action-expert latent (context ``"action_latent"``).
        wrist_image: ``(B, 3, h, w)`` RGB in [0, 1] (``use_wrist_image``).
        context_features: ``(B, C)`` the output of :meth:`ForcePolicy.encode_context`, cached by a
            runtime between 2 Hz RFM calls; when given, ``z`` / ``context_tokens`` / ``action_latent``
            are not read (pooling 816 × 2048 tokens every 20 ms would cost more than the rest of π_F).
    """

    wrench_hist: torch.Tensor | None = None
    proprio_hist: torch.Tensor | None = None
    z: torch.Tensor | None = None
    context_tokens: torch.Tensor | None = None
    context_mask: torch.Tensor | None = None
    action_latent: torch.Tensor | None = None
    wrist_image: torch.Tensor | None = None
    context_features: torch.Tensor | None = None


@dataclass(frozen=True)
class ForcePolicyOutput:
    """π_F's prediction for a batch.

    Attributes:
        frame_6d: ``(B, 6)`` raw 6-D rotation (first two columns before Gram–Schmidt).
        frame: ``(B, 3, 3)`` Σ: columns are the interaction axes x, y, z in the TCP frame (det +1).
        mask_logits: ``(B, 6)`` selection logits, order (fx, fy, fz, tx, ty, tz) in Σ; > 0 ⇔ force axis.
        wrench_norm: ``(B, 6)`` desired wrench in Σ divided by (force_scale_n ×3, torque_scale_nm ×3).
    """

    frame_6d: torch.Tensor
    frame: torch.Tensor
    mask_logits: torch.Tensor
    wrench_norm: torch.Tensor
    wrench_scale: torch.Tensor = field(repr=False)
    _regen_actions: torch.Tensor | None = field(default=None, repr=False)
    _regen_flow: Callable[[torch.Tensor], torch.Tensor] | None = field(default=None, repr=False)

    def desired_wrench(self) -> torch.Tensor:
        """``(B, 6)`` Ŵ in Σ, N and Nm."""
        return self.wrench_norm * self.wrench_scale

    def mask(self, threshold: float = 0.5) -> torch.Tensor:
        """``(B, 6)`` bool S: True where the axis is force-controlled (sigmoid(logit) > threshold)."""
        return torch.sigmoid(self.mask_logits) > threshold

    @property
    def has_regen(self) -> bool:
        """a_F was sampled (a ``+regen`` variant in eval mode)."""
        return self._regen_actions is not None

    @property
    def regen_actions(self) -> torch.Tensor:
        """``(B, K, 8)`` re-generated TCP pose chunk a_F (x, y, z, qw, qx, qy, qz, gripper), base frame."""
        if self._regen_actions is None:
            why = (
                "sampled in eval mode only (policy.eval())"
                if self._regen_flow
                else "not produced by this variant"
            )
            raise ForcePolicyCapabilityError(f"a_F (action re-generation): {why}")
        return self._regen_actions

    def regen_flow_loss(self, target: torch.Tensor) -> torch.Tensor:
        """The a_F head's flow-matching loss against the target chunk ``(B, K, 8)`` (base frame)."""
        if self._regen_flow is None:
            raise ForcePolicyCapabilityError("this force-policy variant has no action re-generation head")
        return self._regen_flow(target)


def _mlp(in_dim: int, hidden: tuple[int, ...]) -> nn.Sequential:
    """Linear → LayerNorm → SiLU, then (Linear → SiLU)*: the norm tames the heterogeneous concat input."""
    layers: list[nn.Module] = [nn.Linear(in_dim, hidden[0]), nn.LayerNorm(hidden[0]), nn.SiLU()]
    for a, b in itertools.pairwise(hidden):
        layers += [nn.Linear(a, b), nn.SiLU()]
    return nn.Sequential(*layers)


class ForcePolicy(nn.Module):
    """π_F (variants: :class:`ForcePolicyConfig`). ``forward`` keeps gradients; ``predict`` does not."""

    def __init__(self, config: ForcePolicyConfig) -> None:
        super().__init__()
        self.config = config
        cfg = config
        self.context_encoder = build_context_encoder(cfg)
        self.image_encoder = (
            WristImageEncoder(cfg.image_channels, cfg.image_feature_dim) if cfg.use_wrist_image else None
        )
        in_dim = 0 if self.context_encoder is None else self.context_encoder.out_dim
        if cfg.use_wrench_proprio:
            in_dim += cfg.history_steps * (cfg.wrench_dim + cfg.proprio_dim)
        if self.image_encoder is not None:
            in_dim += self.image_encoder.out_dim
        self.trunk = _mlp(in_dim, cfg.hidden_sizes)
        self.head = nn.Linear(cfg.hidden_sizes[-1], _HEAD_DIM)
        with torch.no_grad():  # start at Σ = identity, S = 0.5, Ŵ = 0: a neutral, well-conditioned guess
            self.head.weight.mul_(0.1)
            self.head.bias.zero_()
            self.head.bias[0:6] = torch.tensor(_IDENTITY_6D)
        self.regen_head: RegenDenoiser | None = None
        if cfg.has_regen:
            self.regen_head = RegenDenoiser(cfg.hidden_sizes[-1], cfg.regen_horizon, cfg.regen_hidden,
                                            cfg.regen_denoise_steps, cfg.regen_position_scale_m)  # fmt: skip
        scale = [cfg.force_scale_n] * 3 + [cfg.torque_scale_nm] * 3
        self.register_buffer("wrench_scale", torch.tensor(scale), persistent=False)
        # Stats live outside model.safetensors (non-persistent) and go to stats.safetensors instead.
        for name in ("wrench_mean", "wrench_std", "proprio_mean", "proprio_std"):
            self.register_buffer(name, torch.zeros(6 if name.startswith("wrench") else 8), persistent=False)
        self.register_buffer("_feat_mean", torch.zeros(14), persistent=False)
        self.register_buffer("_feat_inv_std", torch.ones(14), persistent=False)
        self.set_normalization(
            NormalizationStats.default(force_scale_n=cfg.force_scale_n, torque_scale_nm=cfg.torque_scale_nm)
        )

    # --- normalisation ------------------------------------------------------------------------
    def set_normalization(self, stats: NormalizationStats | Mapping[str, torch.Tensor]) -> None:
        """Install input statistics (see :mod:`fp2.force_policy.normalization`)."""
        if not isinstance(stats, NormalizationStats):
            stats = NormalizationStats.from_tensors(stats, where="ForcePolicy.set_normalization")
        with torch.no_grad():
            for name, value in stats.to_tensors().items():
                getattr(self, name).copy_(value)
            self._feat_mean.copy_(torch.cat((self.wrench_mean, self.proprio_mean)))
            self._feat_inv_std.copy_(1.0 / torch.cat((self.wrench_std, self.proprio_std)))

    @property
    def normalization(self) -> NormalizationStats:
        return NormalizationStats(
            wrench_mean=self.wrench_mean.clone(),
            wrench_std=self.wrench_std.clone(),
            proprio_mean=self.proprio_mean.clone(),
            proprio_std=self.proprio_std.clone(),
        )

    # --- running it ---------------------------------------------------------------------------
    def encode_context(self, inputs: ForcePolicyInputs) -> torch.Tensor | None:
        """``(B, C)`` context branch output (None for context ``"none"``): the part that changes at 2 Hz."""
        enc = self.context_encoder
        if enc is None:
            return None
        if inputs.context_features is not None:
            return inputs.context_features
        kind = self.config.context
        if kind == "z":
            return enc(inputs.z)
        if kind == "avgpool":
            return enc(inputs.context_tokens, inputs.context_mask)
        return enc(inputs.action_latent)

    def forward(self, inputs: ForcePolicyInputs) -> ForcePolicyOutput:
        self.check_inputs(inputs)
        parts: list[torch.Tensor] = []
        context = self.encode_context(inputs)
        if context is not None:
            parts.append(context)
        if self.config.use_wrench_proprio:
            window = torch.cat((inputs.wrench_hist, proprio_features(inputs.proprio_hist)), dim=-1)
            parts.append(((window - self._feat_mean) * self._feat_inv_std).flatten(1))
        if self.image_encoder is not None:
            parts.append(self.image_encoder(inputs.wrist_image))
        h = self.trunk(torch.cat(parts, dim=-1) if len(parts) > 1 else parts[0])
        out = self.head(h)
        rot6d = out[:, 0:6]
        regen, flow = None, None
        if self.regen_head is not None:
            head, current = self.regen_head, inputs.proprio_hist[:, -1]
            # K denoising steps only where a_F is used (eval); training needs the flow loss alone.
            regen = None if self.training else head.sample(h, current)
            flow = lambda target: head.flow_loss(h, current, target)  # noqa: E731
        return ForcePolicyOutput(
            frame_6d=rot6d,
            frame=rot6d_to_matrix(rot6d),
            mask_logits=out[:, 6:12],
            wrench_norm=out[:, 12:18],
            wrench_scale=self.wrench_scale,
            _regen_actions=regen,
            _regen_flow=flow,
        )

    @torch.inference_mode()
    def predict(self, inputs: ForcePolicyInputs) -> ForcePolicyOutput:
        """``forward`` without autograd (the 50 Hz runtime path)."""
        return self.forward(inputs)

    # --- input checks -------------------------------------------------------------------------
    def check_inputs(self, inputs: ForcePolicyInputs) -> None:
        """Raise ValueError naming the first input that is missing or has the wrong shape for this variant."""
        cfg = self.config
        batch: list[int] = []

        def need(name: str, why: str, rank: int, tail: tuple[int | None, ...]) -> torch.Tensor:
            t = getattr(inputs, name)
            want = "(B, " + ", ".join("·" if d is None else str(d) for d in tail) + ")"
            if t is None:
                raise ValueError(
                    f"ForcePolicyInputs.{name}: required by variant {cfg.variant!r} ({why}), got None"
                )
            if t.ndim != rank or any(d is not None and t.shape[i + 1] != d for i, d in enumerate(tail)):
                raise ValueError(
                    f"ForcePolicyInputs.{name}: expected {want} for variant {cfg.variant!r}, "
                    f"got {tuple(t.shape)}"
                )
            if batch and t.shape[0] != batch[0]:
                raise ValueError(
                    f"ForcePolicyInputs.{name}: batch size {t.shape[0]} != {batch[0]} of the other inputs"
                )
            batch.append(t.shape[0])
            return t

        h = cfg.history_steps
        if self.context_encoder is not None and inputs.context_features is not None:
            need("context_features", "cached encode_context output", 2, (self.context_encoder.out_dim,))
        elif cfg.context == "z":
            need("z", "context='z'", 2, (cfg.z_dim,))
        elif cfg.context == "avgpool":
            tokens = need("context_tokens", "context='avgpool'", 3, (None, cfg.context_dim))
            mask = inputs.context_mask
            bad_mask = mask is not None and (mask.dtype != torch.bool or mask.shape != tokens.shape[:2])
            if bad_mask:
                raise ValueError(
                    f"ForcePolicyInputs.context_mask: expected bool {tuple(tokens.shape[:2])}, "
                    f"got {mask.dtype} {tuple(mask.shape)}"
                )
        elif cfg.context == "action_latent":
            need("action_latent", "context='action_latent'", 3, (None, cfg.context_dim))
        if cfg.use_wrench_proprio:
            need("wrench_hist", "use_wrench_proprio", 3, (h, cfg.wrench_dim))
            need("proprio_hist", "use_wrench_proprio", 3, (h, cfg.proprio_dim))
        elif cfg.has_regen:
            why = "the regen chunk is anchored at the current pose"
            need("proprio_hist", why, 3, (None, cfg.proprio_dim))
        if cfg.use_wrist_image:
            need("wrist_image", "use_wrist_image", 4, (3, *cfg.image_size))


def fake_inputs(
    config: ForcePolicyConfig,
    batch_size: int = 1,
    *,
    num_tokens: int = 16,
    latent_len: int = 8,
    generator: torch.Generator | None = None,
) -> ForcePolicyInputs:
    """Plausible random inputs for ``config`` (tests, benchmarks): all fields any variant may read.

    Tokens get a padding tail (the last quarter of each sample's rows masked out) to exercise the mask.
    """
    g = generator
    b, h = batch_size, config.history_steps
    pos = 0.5 + 0.01 * torch.randn(b, h, 3, generator=g).cumsum(1)
    quat = F.normalize(torch.tensor([0.0, 1.0, 0.0, 0.0]) + 0.05 * torch.randn(b, h, 4, generator=g), dim=-1)
    grip = torch.rand(b, h, 1, generator=g)
    wrench = torch.randn(b, h, 6, generator=g) * torch.tensor([10.0, 10.0, 10.0, 1.0, 1.0, 1.0])
    mask = torch.ones(b, num_tokens, dtype=torch.bool)
    mask[:, num_tokens - max(1, num_tokens // 4) :] = False
    return ForcePolicyInputs(
        wrench_hist=wrench,
        proprio_hist=torch.cat((pos, quat, grip), dim=-1),
        z=torch.randn(b, config.z_dim, generator=g),
        context_tokens=torch.randn(b, num_tokens, config.context_dim, generator=g),
        context_mask=mask,
        action_latent=torch.randn(b, latent_len, config.context_dim, generator=g),
        wrist_image=torch.rand(b, 3, *config.image_size, generator=g),
    )

"""The ``+regen`` variants' action re-generation head a_F: an iterative denoising (flow-matching) head.

The baselines these variants stand for (Force Policy, UniReflex) re-generate the action chunk with an
iterative denoising action head, so a_F does too, and the latency column of Table II compares like with
like: a velocity MLP ``v(x_t, t | h)`` conditioned on π_F's trunk features ``h`` is trained with the
rectified-flow / flow-matching loss (Lipman et al. 2023; π0's action expert) and sampled with
``regen_denoise_steps`` Euler steps from t = 0 to 1.

The chunk lives in a normalised space ``x (B, K, 8)``: position offsets from the current TCP in units of
``regen_position_scale_m``, the quaternion with its sign aligned to the current TCP's (q and −q are one
rotation; the flow must not have to learn both), the gripper. Sampling starts at the prior's mean
(x_0 = 0), so one input gives one chunk: the 50 Hz runtime and a checkpoint round trip are deterministic.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

_TIME_FREQS = 16  # sinusoidal embedding of t ∈ [0, 1]: 2 × 16 features


def _time_embedding(t: torch.Tensor) -> torch.Tensor:
    """``(B,)`` → ``(B, 32)``: sin/cos at geometrically spaced frequencies (1 … 1000 rad per unit t)."""
    freqs = torch.exp(torch.linspace(0.0, math.log(1000.0), _TIME_FREQS, device=t.device, dtype=t.dtype))
    angle = t[:, None] * freqs[None, :]
    return torch.cat((angle.sin(), angle.cos()), dim=-1)


def _align_quat(quat: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """``quat (B, K, 4)`` with each row's sign flipped where it points away from ``reference (B, 4)``."""
    dot = (quat * reference[:, None, :]).sum(-1, keepdim=True)
    return quat * torch.where(dot < 0, -1.0, 1.0)


class RegenDenoiser(nn.Module):
    """a_F: trunk features ``h (B, F)`` + current TCP ``(B, 8)`` → re-generated pose chunk ``(B, K, 8)``."""

    def __init__(
        self, feature_dim: int, horizon: int, hidden: int, steps: int, position_scale_m: float
    ) -> None:
        super().__init__()
        self.horizon, self.steps, self.position_scale_m = horizon, steps, position_scale_m
        self.velocity = nn.Sequential(
            nn.Linear(feature_dim + horizon * 8 + 2 * _TIME_FREQS, hidden),
            nn.SiLU(),
            nn.Linear(hidden, hidden),
            nn.SiLU(),
            nn.Linear(hidden, horizon * 8),
        )

    def _v(self, h: torch.Tensor, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Velocity ``(B, K, 8)`` at ``x (B, K, 8)``, time ``t (B,)``."""
        out = self.velocity(torch.cat((h, x.flatten(1), _time_embedding(t)), dim=-1))
        return out.view(x.shape)

    def normalise(self, chunk: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        """Absolute poses ``(B, K, 8)`` (base frame) → the flow's space, relative to ``current (B, 8)``."""
        pos = (chunk[..., 0:3] - current[:, None, 0:3]) / self.position_scale_m
        return torch.cat((pos, _align_quat(chunk[..., 3:7], current[:, 3:7]), chunk[..., 7:8]), dim=-1)

    def denormalise(self, x: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        """The flow's space → absolute poses: current position + offset, unit quaternion, gripper."""
        pos = current[:, None, 0:3] + self.position_scale_m * x[..., 0:3]
        return torch.cat((pos, F.normalize(x[..., 3:7], dim=-1, eps=1e-8), x[..., 7:8]), dim=-1)

    def sample(self, h: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        """``steps`` Euler steps of the learned flow from x_0 = 0 → chunk ``(B, K, 8)``."""
        x = h.new_zeros(h.shape[0], self.horizon, 8)
        dt = 1.0 / self.steps
        for i in range(self.steps):
            t = h.new_full((h.shape[0],), i * dt)
            x = x + dt * self._v(h, x, t)
        return self.denormalise(x, current)

    def flow_loss(
        self,
        h: torch.Tensor,
        current: torch.Tensor,
        target: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Flow matching: MSE between ``v(x_t, t)`` and ``x_1 − x_0`` on ``x_t = (1 − t) x_0 + t x_1``,
        ``x_0 ~ N(0, I)``, ``t ~ U(0, 1)``, ``x_1`` the normalised target chunk ``(B, K, 8)``."""
        x1 = self.normalise(target.to(h.dtype), current)
        x0 = torch.randn(x1.shape, generator=generator, dtype=x1.dtype, device=x1.device)
        t = torch.rand(x1.shape[0], generator=generator, dtype=x1.dtype, device=x1.device)
        xt = (1.0 - t[:, None, None]) * x0 + t[:, None, None] * x1
        return F.mse_loss(self._v(h, xt, t), x1 - x0)

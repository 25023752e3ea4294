"""Input normalisation for π_F: the proprio transform and the wrench / proprio statistics.

Proprio choice: positions are made *relative to the current TCP position* (last history row), so π_F
is invariant to where in the workspace an interaction happens; the absolute orientation is kept (it
carries the gravity direction and is what Σ, expressed in the TCP frame, depends on) but every
quaternion's sign is aligned with the current one, whose own sign is fixed to ``qw >= 0`` — the
double cover would otherwise flip inputs discontinuously. The gripper opening stays absolute.

Statistics (per-channel mean / std over all samples and steps of these *transformed* features, and
of the raw wrench) are what :meth:`ForcePolicy.set_normalization` takes and what the checkpoint
stores in ``stats.safetensors``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch

STATS_KEYS = ("wrench_mean", "wrench_std", "proprio_mean", "proprio_std")

# Floors on the std so that a channel that barely moved in the demos (e.g. constant orientation)
# does not blow up at test time: force 0.5 N, torque 0.01 Nm (a peg on a rim reads ~0.03 Nm, which is
# where the hole is: a 0.05 floor hid it), position 1 mm, quaternion / gripper 0.01.
_WRENCH_STD_FLOOR = (0.5, 0.5, 0.5, 0.01, 0.01, 0.01)
_PROPRIO_STD_FLOOR = (1e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2, 1e-2)


@dataclass(frozen=True)
class NormalizationStats:
    """Per-channel statistics: wrench ``(6,)`` N / Nm, proprio features ``(8,)`` (m, quaternion, gripper)."""

    wrench_mean: torch.Tensor
    wrench_std: torch.Tensor
    proprio_mean: torch.Tensor
    proprio_std: torch.Tensor

    def __post_init__(self) -> None:
        for name, dim in (("wrench_mean", 6), ("wrench_std", 6), ("proprio_mean", 8), ("proprio_std", 8)):
            t = getattr(self, name)
            if not isinstance(t, torch.Tensor) or tuple(t.shape) != (dim,):
                shape = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
                raise ValueError(f"NormalizationStats.{name}: expected a ({dim},) tensor, got {shape}")
            if not torch.isfinite(t).all():
                raise ValueError(f"NormalizationStats.{name}: contains non-finite values")
        for name in ("wrench_std", "proprio_std"):
            if (getattr(self, name) <= 0).any():
                raise ValueError(f"NormalizationStats.{name}: every std must be > 0")

    @classmethod
    def default(cls, *, force_scale_n: float = 50.0, torque_scale_nm: float = 5.0) -> NormalizationStats:
        """Before data is seen: wrench divided by the fixed scales, proprio features unchanged."""
        return cls(
            wrench_mean=torch.zeros(6),
            wrench_std=torch.tensor([force_scale_n] * 3 + [torque_scale_nm] * 3),
            proprio_mean=torch.zeros(8),
            proprio_std=torch.ones(8),
        )

    def to_tensors(self) -> dict[str, torch.Tensor]:
        return {k: getattr(self, k).detach().float().cpu().clone() for k in STATS_KEYS}

    @classmethod
    def from_tensors(cls, tensors: Mapping[str, torch.Tensor], *, where: str = "stats") -> NormalizationStats:
        missing = [k for k in STATS_KEYS if k not in tensors]
        if missing:
            raise ValueError(f"{where}: missing normalisation tensors {missing}; expected {list(STATS_KEYS)}")
        return cls(**{k: tensors[k].float() for k in STATS_KEYS})


def proprio_features(proprio_hist: torch.Tensor) -> torch.Tensor:
    """``(B, H, 8)`` TCP pose + gripper (base frame) → ``(B, H, 8)`` translation-invariant features.

    See the module docstring: positions minus the current one, sign-aligned quaternions, gripper.
    """
    pos = proprio_hist[..., 0:3] - proprio_hist[..., -1:, 0:3]
    quat = proprio_hist[..., 3:7]
    ref = quat[..., -1:, :]
    ref = torch.where(ref[..., :1] < 0, -ref, ref)
    quat = torch.where((quat * ref).sum(-1, keepdim=True) < 0, -quat, quat)
    return torch.cat((pos, quat, proprio_hist[..., 7:8]), dim=-1)


def compute_normalization_stats(wrench_hist: torch.Tensor, proprio_hist: torch.Tensor) -> NormalizationStats:
    """Statistics from training windows: ``wrench_hist (N, H, 6)`` N / Nm, ``proprio_hist (N, H, 8)``."""
    if wrench_hist.ndim != 3 or wrench_hist.shape[-1] != 6:
        raise ValueError(
            f"compute_normalization_stats: wrench_hist expected (N, H, 6), got {tuple(wrench_hist.shape)}"
        )
    if proprio_hist.ndim != 3 or proprio_hist.shape[-1] != 8:
        raise ValueError(
            f"compute_normalization_stats: proprio_hist expected (N, H, 8), got {tuple(proprio_hist.shape)}"
        )
    w = wrench_hist.detach().double().reshape(-1, 6)
    p = proprio_features(proprio_hist.detach().double()).reshape(-1, 8)
    if w.shape[0] < 2 or p.shape[0] < 2:
        raise ValueError("compute_normalization_stats: need at least 2 samples")
    floor_w = torch.tensor(_WRENCH_STD_FLOOR, dtype=torch.float64)
    floor_p = torch.tensor(_PROPRIO_STD_FLOOR, dtype=torch.float64)
    return NormalizationStats(
        wrench_mean=w.mean(0).float(),
        wrench_std=torch.maximum(w.std(0), floor_w).float(),
        proprio_mean=p.mean(0).float(),
        proprio_std=torch.maximum(p.std(0), floor_p).float(),
    )

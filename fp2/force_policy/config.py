"""``ForcePolicyConfig`` and the named variants of the paper's Table II ablations.

Variant names (each also with a ``+regen`` suffix that adds the action re-generation head ``a_F``):

=============  ==============================  ====================================
name           inputs                          Table II row
=============  ==============================  ====================================
``fp2``        z, (W, P)                       Ours (the default)
``z_only``     z                               (A) z
``wp_only``    (W, P)                          (A) (W, P)
``avgpool_wp`` AvgPool(C), (W, P)              (B) masked mean of the RFM tokens
``latent_wp``  Latent(a), (W, P)               (B) pooled action-expert latent
``fp2_wrist``  z, (W, P), I_wrist              (C) + wrist camera (small CNN)
=============  ==============================  ====================================

``fp2+regen`` is row (C) "(Σ, S, Ŵ), a_F" and ``fp2_wrist+regen`` the Force-Policy-like baseline.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from fp2.config import ConfigError

ContextKind = Literal["z", "none", "avgpool", "action_latent"]

REGEN_SUFFIX = "+regen"
DEFAULT_REGEN_HORIZON = 16
"""Steps of the re-generated pose chunk (0.32 s at 50 Hz) when a ``+regen`` variant does not say."""


_POSITIVE_INTS = (
    "z_dim", "context_dim", "context_width", "history_steps", "regen_hidden", "regen_denoise_steps",
    "image_feature_dim",
)  # fmt: skip


@dataclass(frozen=True)
class ForcePolicyLossWeights:
    """Weights of :func:`fp2.force_policy.loss.force_policy_loss`'s terms.

    ``wrench_position_axes`` scales the Ŵ L1 on axes whose *target* S bit is 0: the controller ignores
    Ŵ there, so those axes get a light weight only to keep Ŵ sane if S is mispredicted.
    ``wrench_tcp`` weights an L1 on the commanded wrench as the robot applies it, Σ (S ⊙ Ŵ) in the TCP
    frame: Σ and Ŵ learnt apart compound their errors (a 14° Σ error tilts a 10 N push into a 2.4 N
    sideways force that walked a peg off its rim in the oracle runs), and where every force axis is
    selected Σ is only a parametrisation of Ŵ.
    """

    frame: float = 1.0
    mask: float = 1.0
    wrench: float = 1.0
    wrench_position_axes: float = 0.1
    wrench_tcp: float = 0.5
    regen: float = 1.0


@dataclass(frozen=True)
class ForcePolicyConfig:
    """π_F: (context, wrench history, proprio history[, wrist image]) → (Σ, S, Ŵ)[, a_F].

    Histories are ``(B, H, ·)`` ordered oldest → newest at 50 Hz; the last row is the current tick.
    Wrench is raw N / Nm in the TCP frame (normalised inside with stats); proprio is
    :data:`fp2.backend.TCP_POSE_QUAT_GRIPPER` in the base frame.
    """

    variant: str = "fp2"
    context: ContextKind = "z"
    use_wrench_proprio: bool = True
    use_wrist_image: bool = False
    regen_horizon: int = 0
    z_dim: int = 256
    context_dim: int = 2048
    """Raw D of the RFM tokens (``avgpool``) or of the action-expert latent (``action_latent``)."""
    context_width: int = 256
    """Width the pooled tokens / latent are projected to (comparable with ``z_dim``)."""
    wrench_dim: int = 6
    proprio_dim: int = 8
    history_steps: int = 25
    hidden_sizes: tuple[int, ...] = (256, 256)
    regen_hidden: int = 256
    regen_denoise_steps: int = 10
    """Euler steps of a_F's flow-matching sampler (:mod:`fp2.force_policy.regen`) per inference."""
    image_size: tuple[int, int] = (64, 64)
    image_channels: tuple[int, ...] = (16, 32, 64)
    image_feature_dim: int = 64
    force_scale_n: float = 50.0
    torque_scale_nm: float = 5.0
    regen_position_scale_m: float = 0.05
    """Re-generated positions are predicted as offsets from the current TCP in units of this."""
    loss: ForcePolicyLossWeights = field(default_factory=ForcePolicyLossWeights)

    def __post_init__(self) -> None:
        for name in ("hidden_sizes", "image_size", "image_channels"):  # lists from JSON / kwargs
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if self.context not in ("z", "none", "avgpool", "action_latent"):
            raise ConfigError(
                f"ForcePolicyConfig.context: {self.context!r} is not one of "
                "['z', 'none', 'avgpool', 'action_latent']"
            )
        if self.context == "none" and not self.use_wrench_proprio and not self.use_wrist_image:
            raise ConfigError(
                "ForcePolicyConfig: no input at all (context='none', no wrench/proprio, no image)"
            )
        if self.wrench_dim != 6:
            raise ConfigError(
                f"ForcePolicyConfig.wrench_dim: expected 6 (fx, fy, fz, tx, ty, tz), got {self.wrench_dim}"
            )
        if self.proprio_dim != 8:
            raise ConfigError(
                "ForcePolicyConfig.proprio_dim: expected 8 (x, y, z, qw, qx, qy, qz, gripper), "
                f"got {self.proprio_dim}"
            )
        for name in _POSITIVE_INTS:
            if getattr(self, name) < 1:
                raise ConfigError(f"ForcePolicyConfig.{name}: expected >= 1, got {getattr(self, name)}")
        if self.regen_horizon < 0:
            raise ConfigError(f"ForcePolicyConfig.regen_horizon: expected >= 0, got {self.regen_horizon}")
        if not self.hidden_sizes or min(self.hidden_sizes) < 1:
            raise ConfigError(
                f"ForcePolicyConfig.hidden_sizes: expected positive widths, got {self.hidden_sizes}"
            )
        if len(self.image_size) != 2 or min(self.image_size) < 8:
            raise ConfigError(f"ForcePolicyConfig.image_size: expected (h, w) >= 8, got {self.image_size}")
        if not self.image_channels or min(self.image_channels) < 1:
            raise ConfigError(
                f"ForcePolicyConfig.image_channels: expected positive widths, got {self.image_channels}"
            )
        for name in ("force_scale_n", "torque_scale_nm", "regen_position_scale_m"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"ForcePolicyConfig.{name}: expected > 0, got {getattr(self, name)}")

    @property
    def has_regen(self) -> bool:
        return self.regen_horizon > 0


_BASE_VARIANTS: dict[str, dict[str, Any]] = {
    "fp2": {"context": "z", "use_wrench_proprio": True, "use_wrist_image": False},
    "z_only": {"context": "z", "use_wrench_proprio": False, "use_wrist_image": False},
    "wp_only": {"context": "none", "use_wrench_proprio": True, "use_wrist_image": False},
    "avgpool_wp": {"context": "avgpool", "use_wrench_proprio": True, "use_wrist_image": False},
    "latent_wp": {"context": "action_latent", "use_wrench_proprio": True, "use_wrist_image": False},
    "fp2_wrist": {"context": "z", "use_wrench_proprio": True, "use_wrist_image": True},
}

FORCE_POLICY_VARIANTS: dict[str, dict[str, Any]] = {
    **{name: {**over, "regen_horizon": 0} for name, over in _BASE_VARIANTS.items()},
    **{
        name + REGEN_SUFFIX: {**over, "regen_horizon": DEFAULT_REGEN_HORIZON}
        for name, over in _BASE_VARIANTS.items()
    },
}
"""Variant name → the :class:`ForcePolicyConfig` fields that define it."""

_DEFINING_KEYS = ("context", "use_wrench_proprio", "use_wrist_image")


def make_force_policy_config(variant: str = "fp2", **dims: Any) -> ForcePolicyConfig:
    """Build the config of a named variant; ``dims`` set the other fields (``z_dim=…``, ``history_steps=…``).

    A ``+regen`` variant accepts any ``regen_horizon >= 1``; the fields that define a variant
    (context, inputs) cannot be overridden — pick another variant or build ``ForcePolicyConfig`` directly.
    """
    if variant not in FORCE_POLICY_VARIANTS:
        raise ConfigError(f"unknown force-policy variant {variant!r}; valid: {sorted(FORCE_POLICY_VARIANTS)}")
    fields = {f.name for f in dataclasses.fields(ForcePolicyConfig)}
    unknown = sorted(set(dims) - fields)
    if unknown:
        raise ConfigError(f"make_force_policy_config: unknown field(s) {unknown}; known: {sorted(fields)}")
    fixed = sorted(set(dims) & {*_DEFINING_KEYS, "variant"})
    if fixed:
        raise ConfigError(
            f"make_force_policy_config({variant!r}): {fixed} define the variant and cannot be overridden"
        )
    if "regen_horizon" in dims:
        wants_regen = variant.endswith(REGEN_SUFFIX)
        need = "needs >= 1" if wants_regen else "must be 0; use the +regen variant"
        if wants_regen != (dims["regen_horizon"] > 0):
            raise ConfigError(
                f"make_force_policy_config({variant!r}): regen_horizon={dims['regen_horizon']} "
                f"contradicts the variant ({need})"
            )
    return ForcePolicyConfig(variant=variant, **{**FORCE_POLICY_VARIANTS[variant], **dims})

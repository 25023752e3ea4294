"""π_F, FP2's 50 Hz force-control policy: (z, W_{t−H:t}, P_{t−H:t}) → (Σ, S, Ŵ).

Quick use::

    from fp2.force_policy import ForcePolicy, make_force_policy_config, fake_inputs
    policy = ForcePolicy(make_force_policy_config("fp2", z_dim=256)).eval()
    out = policy.predict(fake_inputs(policy.config))
    out.frame, out.mask(), out.desired_wrench()   # (1, 3, 3), (1, 6) bool, (1, 6) N / Nm

Variants for the paper's Table II are in :data:`FORCE_POLICY_VARIANTS`; training uses
:func:`force_policy_loss`; checkpoints go through :func:`save_force_policy` / :func:`load_force_policy`.

The names below are resolved on first use (:mod:`fp2.lazy`), so ``fp2.force_policy.config`` (the
variant table the CLI lists in ``--help``) imports without torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fp2.lazy import lazy_exports

if TYPE_CHECKING:
    from fp2.force_policy.config import (
        DEFAULT_REGEN_HORIZON,
        FORCE_POLICY_VARIANTS,
        ForcePolicyConfig,
        ForcePolicyLossWeights,
        make_force_policy_config,
    )
    from fp2.force_policy.io import (
        CHECKPOINT_TYPE,
        load_force_policy,
        save_force_policy,
    )
    from fp2.force_policy.loss import (
        AXES,
        ForcePolicyTargets,
        force_policy_loss,
    )
    from fp2.force_policy.model import (
        ForcePolicy,
        ForcePolicyCapabilityError,
        ForcePolicyInputs,
        ForcePolicyOutput,
        fake_inputs,
    )
    from fp2.force_policy.normalization import (
        NormalizationStats,
        compute_normalization_stats,
        proprio_features,
    )
    from fp2.force_policy.rotation import (
        geodesic_angle_deg,
        matrix_to_rot6d,
        rot6d_to_matrix,
    )

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "DEFAULT_REGEN_HORIZON": "fp2.force_policy.config",
        "FORCE_POLICY_VARIANTS": "fp2.force_policy.config",
        "ForcePolicyConfig": "fp2.force_policy.config",
        "ForcePolicyLossWeights": "fp2.force_policy.config",
        "make_force_policy_config": "fp2.force_policy.config",
        "CHECKPOINT_TYPE": "fp2.force_policy.io",
        "load_force_policy": "fp2.force_policy.io",
        "save_force_policy": "fp2.force_policy.io",
        "AXES": "fp2.force_policy.loss",
        "ForcePolicyTargets": "fp2.force_policy.loss",
        "force_policy_loss": "fp2.force_policy.loss",
        "ForcePolicy": "fp2.force_policy.model",
        "ForcePolicyCapabilityError": "fp2.force_policy.model",
        "ForcePolicyInputs": "fp2.force_policy.model",
        "ForcePolicyOutput": "fp2.force_policy.model",
        "fake_inputs": "fp2.force_policy.model",
        "NormalizationStats": "fp2.force_policy.normalization",
        "compute_normalization_stats": "fp2.force_policy.normalization",
        "proprio_features": "fp2.force_policy.normalization",
        "geodesic_angle_deg": "fp2.force_policy.rotation",
        "matrix_to_rot6d": "fp2.force_policy.rotation",
        "rot6d_to_matrix": "fp2.force_policy.rotation",
    },
)

__all__ = [
    "AXES",
    "CHECKPOINT_TYPE",
    "DEFAULT_REGEN_HORIZON",
    "FORCE_POLICY_VARIANTS",
    "ForcePolicy",
    "ForcePolicyCapabilityError",
    "ForcePolicyConfig",
    "ForcePolicyInputs",
    "ForcePolicyLossWeights",
    "ForcePolicyOutput",
    "ForcePolicyTargets",
    "NormalizationStats",
    "compute_normalization_stats",
    "fake_inputs",
    "force_policy_loss",
    "geodesic_angle_deg",
    "load_force_policy",
    "make_force_policy_config",
    "matrix_to_rot6d",
    "proprio_features",
    "rot6d_to_matrix",
    "save_force_policy",
]

"""π_F's training loss and metrics.

Choices (the paper says "L1 on Σ and Ŵ, BCE on S"; where it is silent):

- **Σ**: L1 between the raw 6-D output and the target's first two columns. The loss is convex in
  the network's output, so it adds no spurious minima of its own; L1 on the Gram–Schmidt *matrix* has spurious
  minima near 180° (overfitting 32 random frames, it left 2 of 32 at 148° and 180°; the 6-D loss
  brought all 32 under 0.1°). It also pins each raw column to unit norm, keeping Gram–Schmidt well
  conditioned. An optional per-sample ``frame_weight`` can drop samples whose label frame is arbitrary.
- **Ŵ**: L1 on the wrench normalised by the fixed scales (50 N / 5 Nm), on all 6 axes; axes whose
  target S bit is 0 (position-controlled: the controller ignores Ŵ there) count with
  ``loss.wrench_position_axes`` (0.1) so that force axes dominate, yet a mispredicted S bit still
  meets a sane Ŵ (the measured reaction wrench the labels put there) rather than an untrained one.
- **S**: BCE with logits per axis.
- **Σ (S ⊙ Ŵ)**: L1 on the commanded wrench rotated into the TCP frame (S as probabilities), normalised
  like Ŵ — what the robot actually applies, so Σ and Ŵ errors cannot compound unseen.
- **a_F** (regen variants): the denoising head's flow-matching loss (:mod:`fp2.force_policy.regen`);
  where a_F was sampled (eval mode) the metric ``regen_l1`` is the L1 of the sampled chunk: position
  offsets in units of ``regen_position_scale_m``, the quaternion after aligning its sign with the
  target (q and −q are one rotation), and the gripper.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from fp2.force_policy.config import ForcePolicyConfig
from fp2.force_policy.model import ForcePolicyOutput
from fp2.force_policy.rotation import geodesic_angle_deg, matrix_to_rot6d

AXES = ("fx", "fy", "fz", "tx", "ty", "tz")


@dataclass(frozen=True)
class ForcePolicyTargets:
    """Recovered labels for a batch (see notes/interaction-labels.md).

    Attributes:
        frame: ``(B, 3, 3)`` Σ in the TCP frame (columns x, y, z).
        mask: ``(B, 6)`` S, bool or {0, 1} float; 1 = force-controlled axis of Σ.
        wrench: ``(B, 6)`` Ŵ in Σ, N and Nm (not normalised).
        regen_actions: ``(B, K, 8)`` TCP pose chunk for ``+regen`` variants, base frame.
        frame_weight: ``(B,)`` optional per-sample weight of the Σ term (default 1).
    """

    frame: torch.Tensor
    mask: torch.Tensor
    wrench: torch.Tensor
    regen_actions: torch.Tensor | None = None
    frame_weight: torch.Tensor | None = None


def _check_targets(output: ForcePolicyOutput, targets: ForcePolicyTargets, config: ForcePolicyConfig) -> None:
    b = output.frame.shape[0]
    for name, shape in (("frame", (b, 3, 3)), ("mask", (b, 6)), ("wrench", (b, 6))):
        got = tuple(getattr(targets, name).shape)
        if got != shape:
            raise ValueError(f"ForcePolicyTargets.{name}: expected {shape}, got {got}")
    if targets.frame_weight is not None and tuple(targets.frame_weight.shape) != (b,):
        got = tuple(targets.frame_weight.shape)
        raise ValueError(f"ForcePolicyTargets.frame_weight: expected ({b},), got {got}")
    if config.has_regen:
        want = (b, config.regen_horizon, 8)
        if targets.regen_actions is None:
            raise ValueError(
                f"ForcePolicyTargets.regen_actions: required by variant {config.variant!r}, got None"
            )
        got = tuple(targets.regen_actions.shape)
        if got != want:
            raise ValueError(f"ForcePolicyTargets.regen_actions: expected {want}, got {got}")


def regen_l1(pred: torch.Tensor, target: torch.Tensor, position_scale_m: float) -> torch.Tensor:
    """L1 between pose chunks ``(B, K, 8)``, positions in units of ``position_scale_m`` (the offsets'
    anchor, the current TCP, cancels in the difference)."""
    pos = (pred[..., 0:3] - target[..., 0:3]).abs().sum(-1) / position_scale_m
    q, qt = pred[..., 3:7], target[..., 3:7]
    qt = qt * torch.where((q * qt).sum(-1, keepdim=True) < 0, -1.0, 1.0)
    quat = (q - qt).abs().sum(-1)
    grip = (pred[..., 7] - target[..., 7]).abs()
    return ((pos + quat + grip) / 8.0).mean()


def _in_tcp(frame: torch.Tensor, wrench: torch.Tensor) -> torch.Tensor:
    """``(B, 6)`` wrench in Σ (``frame`` (B, 3, 3), Σ → TCP) rotated into the TCP frame, force and torque."""
    f = torch.einsum("bij,bj->bi", frame, wrench[:, 0:3])
    t = torch.einsum("bij,bj->bi", frame, wrench[:, 3:6])
    return torch.cat([f, t], dim=1)


def force_policy_loss(
    output: ForcePolicyOutput, targets: ForcePolicyTargets, config: ForcePolicyConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    """Weighted sum of the Σ, S, Ŵ (and a_F) terms, and detached metrics (accuracies, degrees, N, Nm)."""
    _check_targets(output, targets, config)
    w = config.loss
    mask_t = targets.mask.to(output.mask_logits.dtype)

    frame_l1 = (output.frame_6d - matrix_to_rot6d(targets.frame)).abs().mean(dim=-1)
    if targets.frame_weight is not None:
        frame_l1 = frame_l1 * targets.frame_weight.to(frame_l1.dtype)
    loss_frame = frame_l1.mean()
    loss_mask = F.binary_cross_entropy_with_logits(output.mask_logits, mask_t)
    wrench_t = targets.wrench / output.wrench_scale
    axis_w = mask_t + (1.0 - mask_t) * w.wrench_position_axes
    loss_wrench = ((output.wrench_norm - wrench_t).abs() * axis_w).mean()
    # The wrench as commanded, in the TCP frame: Σ (S ⊙ Ŵ) per force/torque block (see the weights' doc).
    scale = output.wrench_scale
    pred_tcp = _in_tcp(output.frame, torch.sigmoid(output.mask_logits) * output.wrench_norm)
    target_tcp = _in_tcp(targets.frame.to(pred_tcp.dtype), mask_t * targets.wrench / scale)
    loss_wrench_tcp = (pred_tcp - target_tcp).abs().mean()
    loss = w.frame * loss_frame + w.mask * loss_mask + w.wrench * loss_wrench + w.wrench_tcp * loss_wrench_tcp
    metrics: dict[str, float] = {}
    if config.has_regen:
        assert targets.regen_actions is not None  # checked above
        loss_regen = output.regen_flow_loss(targets.regen_actions)
        loss = loss + w.regen * loss_regen
        metrics["loss_regen"] = float(loss_regen.detach())
        if output.has_regen:
            with torch.no_grad():
                l1 = regen_l1(output.regen_actions, targets.regen_actions, config.regen_position_scale_m)
            metrics["regen_l1"] = float(l1)

    with torch.no_grad():
        pred_mask = output.mask_logits > 0
        correct = pred_mask == (mask_t > 0.5)
        werr = (output.desired_wrench() - targets.wrench).abs()
        metrics.update(
            loss=float(loss.detach()),
            loss_frame=float(loss_frame.detach()),
            loss_mask=float(loss_mask.detach()),
            loss_wrench=float(loss_wrench.detach()),
            loss_wrench_tcp=float(loss_wrench_tcp.detach()),
            mask_acc=float(correct.all(dim=-1).float().mean()),
            mask_acc_axis=float(correct.float().mean()),
            frame_err_deg=float(geodesic_angle_deg(output.frame, targets.frame).mean()),
            wrench_err_n=float(werr[:, 0:3].mean()),
            wrench_err_nm=float(werr[:, 3:6].mean()),
        )
        per_axis = correct.float().mean(dim=0)
        for i, axis in enumerate(AXES):
            metrics[f"mask_acc_{axis}"] = float(per_axis[i])
    return loss, metrics

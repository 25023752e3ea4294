"""FP2's TCP-pose chunks ↔ the normalised action/state vectors a lerobot policy learns.

A lerobot policy (GR00T N1.7, LingBot-VA, …) predicts a normalised action vector per step; FP2 wants
absolute TCP targets in :data:`fp2.backend.TCP_POSE_QUAT_GRIPPER`. The codec uses the toy RFM's pose-delta
parameterisation (:mod:`fp2_adapters.toy.pose_delta`): each chunk step ``k`` becomes

    model_action[k] = ((Δp, Δr)[k] − delta_mean[k]) / delta_std[k]  ⊕  (2 · gripper[k] − 1)    (7 values)

with ``Δp`` (m) and the rotation vector ``Δr`` (rad) relative to the current TCP pose in the base frame,
i.e. a state-relative EEF chunk (GR00T's "relative EEF" actions). Decoding always gives unit quaternions
in the current orientation's hemisphere and a gripper in [0, 1]. The state is z-scored
(``(state − state_mean) / state_std``). Statistics come from data (:meth:`TcpDeltaCodec.fit`) and travel
in the checkpoint's stats file, outside the policy's own weights.
"""

from __future__ import annotations

import torch

from fp2_adapters.toy.pose_delta import (
    POSE_DELTA_DIM,
    compute_normalization,
    delta_to_pose,
    pose_to_delta,
)

MODEL_ACTION_DIM = POSE_DELTA_DIM + 1
"""Normalised ``(dx, dy, dz, rx, ry, rz, gripper)`` per chunk step."""
TCP_STATE_DIM = 8
# Before data statistics are set: ~2 cm / ~0.1 rad per chunk step, as the toy RFM assumes.
_DEFAULT_DELTA_STD = (0.02, 0.02, 0.02, 0.1, 0.1, 0.1)


class TcpDeltaCodec:
    """Encodes ``state (B, 8)`` / ``action (B, H_a, 8)`` for a policy and decodes its ``(B, H_a, 7)`` output.

    Example::

        codec = TcpDeltaCodec(chunk_length=16)
        codec.fit(state, action, action_is_pad)           # (N, 8), (N, 16, 8), (N, 16)
        model_action = codec.encode_action(state, action)  # (N, 16, 7), what the policy is trained on
        tcp = codec.decode_action(state, model_action)     # (N, 16, 8) again
    """

    def __init__(self, chunk_length: int) -> None:
        if chunk_length < 1:
            raise ValueError(f"TcpDeltaCodec.chunk_length: expected >= 1, got {chunk_length}")
        self.chunk_length = chunk_length
        self.state_mean = torch.zeros(TCP_STATE_DIM)
        self.state_std = torch.ones(TCP_STATE_DIM)
        self.delta_mean = torch.zeros(chunk_length, POSE_DELTA_DIM)
        self.delta_std = torch.tensor(_DEFAULT_DELTA_STD).expand(chunk_length, -1).clone()

    # --- statistics ------------------------------------------------------------------------------
    def stats(self) -> dict[str, torch.Tensor]:
        """``state_mean/std (8,)``, ``delta_mean/std (H_a, 6)`` (what the checkpoint's stats file holds)."""
        return {
            "state_mean": self.state_mean,
            "state_std": self.state_std,
            "delta_mean": self.delta_mean,
            "delta_std": self.delta_std,
        }

    def set_stats(self, **stats: torch.Tensor) -> None:
        """Set any of the statistics in :meth:`stats`; shapes are checked, stds must be > 0."""
        own = self.stats()
        for name, value in stats.items():
            if name not in own:
                raise ValueError(f"TcpDeltaCodec: unknown statistic {name!r}; expected one of {sorted(own)}")
            value = torch.as_tensor(value, dtype=torch.float32).cpu()
            try:
                value = value.expand_as(own[name]).clone()
            except RuntimeError as e:
                raise ValueError(
                    f"TcpDeltaCodec: {name} has shape {tuple(value.shape)}, expected {tuple(own[name].shape)}"
                ) from e
            if name.endswith("_std") and not bool((value > 0).all()):
                raise ValueError(f"TcpDeltaCodec: {name} must be > 0 everywhere")
            setattr(self, name, value)

    def fit(
        self, state: torch.Tensor, action: torch.Tensor, action_is_pad: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """Statistics from demos: ``state (N, 8)``, ``action (N, H_a, 8)``, ``action_is_pad (N, H_a)``."""
        self._check(state, action)
        stats = compute_normalization(
            state.cpu(), action.cpu(), None if action_is_pad is None else action_is_pad.cpu()
        )
        self.set_stats(**stats)
        return self.stats()

    # --- encode / decode -------------------------------------------------------------------------
    def encode_state(self, state: torch.Tensor) -> torch.Tensor:
        """``(B, 8)`` TCP pose + gripper → ``(B, 8)`` z-scored."""
        return (state - self.state_mean.to(state)) / self.state_std.to(state)

    def encode_action(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Absolute ``action (B, H_a, 8)`` relative to ``state (B, 8)`` → ``(B, H_a, 7)`` normalised."""
        self._check(state, action)
        delta, gripper = pose_to_delta(state.float(), action.float())
        delta = (delta - self.delta_mean.to(delta)) / self.delta_std.to(delta)
        return torch.cat((delta, (2.0 * gripper.clamp(0.0, 1.0) - 1.0)[..., None]), dim=-1)

    def decode_action(self, state: torch.Tensor, model_action: torch.Tensor) -> torch.Tensor:
        """``model_action (B, H_a, ≥7)`` (extra padded dims ignored) → absolute ``(B, H_a, 8)`` targets."""
        if model_action.ndim != 3 or model_action.shape[1] != self.chunk_length:
            raise ValueError(
                f"TcpDeltaCodec.decode_action: expected (B, {self.chunk_length}, >=7), "
                f"got {tuple(model_action.shape)}"
            )
        if model_action.shape[-1] < MODEL_ACTION_DIM:
            raise ValueError(
                f"TcpDeltaCodec.decode_action: the policy returned {model_action.shape[-1]} action dims, "
                f"expected >= {MODEL_ACTION_DIM} (dx, dy, dz, rx, ry, rz, gripper)"
            )
        out = model_action[..., :MODEL_ACTION_DIM].float()
        delta = out[..., :POSE_DELTA_DIM] * self.delta_std.to(out) + self.delta_mean.to(out)
        gripper = ((out[..., POSE_DELTA_DIM] + 1.0) / 2.0).clamp(0.0, 1.0)
        return delta_to_pose(state.float(), delta, gripper)

    def _check(self, state: torch.Tensor, action: torch.Tensor) -> None:
        if state.ndim != 2 or state.shape[-1] != TCP_STATE_DIM:
            raise ValueError(
                f"TcpDeltaCodec: state must be (B, 8) TCP pose + gripper, got {tuple(state.shape)}"
            )
        expected = (state.shape[0], self.chunk_length, TCP_STATE_DIM)
        if tuple(action.shape) != expected:
            raise ValueError(
                f"TcpDeltaCodec: action must be {expected} absolute TCP targets, got {tuple(action.shape)}"
            )


class CodecNormalization:
    """Mixin for backends whose normalisation is a :class:`TcpDeltaCodec` in ``self.codec``: stage 1's
    :meth:`fp2.backend.RFMBackend.fit_normalization` fits the codec (no wrench input)."""

    codec: TcpDeltaCodec
    fitted_stats: bool = True
    """False while the codec holds no statistics from data (a checkpoint lerobot saved without ``fp2/``)."""

    def fit_normalization(
        self,
        state: torch.Tensor,
        action: torch.Tensor,
        action_is_pad: torch.Tensor | None = None,
        wrench: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Codec statistics from demos (``state (N, 8)``, ``action (N, H_a, 8)``); the wrench is unused."""
        stats = self.codec.fit(state, action, action_is_pad)
        self.fitted_stats = True
        return stats

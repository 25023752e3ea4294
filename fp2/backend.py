"""The backend contract: how any RFM exposes its action chunk and contextual tokens to FP2.

Batches follow lerobot's key conventions (``Batch`` is a plain mapping):

- ``"observation.images.<cam>"``: ``(B, 3, H, W)`` float in [0, 1]
- ``"observation.state"``: ``(B, P)`` float — TCP pose (see :data:`TCP_POSE_QUAT_GRIPPER`) + gripper
- ``"task"``: ``list[str]`` of length B — the instruction
- ``"action"``: ``(B, H_a, A)`` float — only for :meth:`RFMBackend.training_loss`

One call of :meth:`RFMBackend.infer` returns everything FP2 needs from the RFM at 2 Hz; a backend
must not run its backbone twice to produce chunk and tokens.
"""

from __future__ import annotations

import abc
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import torch

from fp2.errors import FP2Error

Batch = Mapping[str, Any]


class BackendCapabilityError(FP2Error, NotImplementedError):
    """The backend cannot produce what was asked (e.g. it has no separate action-expert latent)."""


@dataclass(frozen=True)
class ActionLayout:
    """How one action vector is laid out. Poses are TCP poses in the robot base frame, metres.

    ``rotation`` names the orientation encoding of ``names[3:7]`` (``quat_wxyz``: unit quaternion,
    scalar first). ``gripper`` is the opening command in [0, 1] (1 = open) or absent.
    """

    names: tuple[str, ...]
    rotation: str = "quat_wxyz"
    frame: str = "base"
    position_units: str = "m"

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def has_gripper(self) -> bool:
        return "gripper" in self.names


TCP_POSE_QUAT_GRIPPER = ActionLayout(names=("x", "y", "z", "qw", "qx", "qy", "qz", "gripper"))
"""FP2's canonical action/proprio layout: TCP position (m), orientation quaternion (w, x, y, z), gripper."""


@dataclass(frozen=True)
class RFMOutput:
    """One inference call's result.

    Attributes:
        actions: ``(B, H_a, A)`` action chunk in the backend's :class:`ActionLayout`.
        action_period_s: seconds between consecutive chunk entries (e.g. 1/15 s).
        tokens: ``(B, S, D)`` contextual tokens (e.g. the VLM prefix hidden states).
        token_mask: ``(B, S)`` bool, True where a token is valid (not padding).
        action_start_s: time of ``actions[:, 0]`` after the observation (s), when the backend knows its
            chunks' timing; None: unknown (the runtime's alignment then places the chunk by DTW alone).
    """

    actions: torch.Tensor
    action_period_s: float
    tokens: torch.Tensor
    token_mask: torch.Tensor
    _action_latent: torch.Tensor | None = field(default=None, repr=False)
    backend: str = ""
    action_start_s: float | None = None

    def __post_init__(self) -> None:
        if self.actions.ndim != 3:
            raise ValueError(
                f"RFMOutput.actions: expected (B, H_a, A), got shape {tuple(self.actions.shape)}"
            )
        if self.tokens.ndim != 3:
            raise ValueError(f"RFMOutput.tokens: expected (B, S, D), got shape {tuple(self.tokens.shape)}")
        if self.token_mask.shape != self.tokens.shape[:2] or self.token_mask.dtype != torch.bool:
            raise ValueError(
                f"RFMOutput.token_mask: expected bool {tuple(self.tokens.shape[:2])}, "
                f"got {self.token_mask.dtype} {tuple(self.token_mask.shape)}"
            )
        if self.action_period_s <= 0:
            raise ValueError(f"RFMOutput.action_period_s: expected > 0, got {self.action_period_s}")
        if self.action_start_s is not None and not math.isfinite(self.action_start_s):
            raise ValueError(
                f"RFMOutput.action_start_s: expected a finite time (s) or None, got {self.action_start_s}"
            )

    @property
    def has_action_latent(self) -> bool:
        return self._action_latent is not None

    @property
    def action_latent(self) -> torch.Tensor:
        """``(B, L, D_a)`` action-expert latent (for the ``Latent(a)`` ablation)."""
        if self._action_latent is None:
            raise BackendCapabilityError(
                f"backend {self.backend or '?'} does not expose an action-expert latent"
            )
        return self._action_latent


class RFMBackend(abc.ABC):
    """A frozen-able RFM behind FP2. Subclass this in an adapter plugin.

    Class attributes a subclass sets: ``name``. Properties describe the model; methods run it.
    """

    name: str = "backend"
    num_forward_calls: int = 0
    """Backbone passes run so far; adapters increment it once per backbone pass (``fp2 inspect`` checks
    that one :meth:`infer` costs exactly one)."""

    # --- what the model is -------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def module(self) -> torch.nn.Module:
        """The underlying torch module (what peft wraps and what stage 1 trains).

        Give it a setter too: :func:`fp2.lora.apply_lora` replaces it with the peft wrapper.
        """

    @property
    @abc.abstractmethod
    def token_dim(self) -> int:
        """D of the contextual tokens."""

    @property
    @abc.abstractmethod
    def chunk_length(self) -> int:
        """H_a, the number of actions in one chunk."""

    @property
    @abc.abstractmethod
    def action_period_s(self) -> float:
        """Seconds between chunk entries."""

    @property
    @abc.abstractmethod
    def action_layout(self) -> ActionLayout:
        """Layout of one action vector."""

    @property
    @abc.abstractmethod
    def lora_target_modules(self) -> tuple[str, ...]:
        """Module-name suffixes that ``peft.LoraConfig(target_modules=...)`` should wrap."""

    @property
    def training_clip_offsets_s(self) -> tuple[float, ...] | None:
        """Times (s, from the current frame) of the image clip :meth:`training_loss` needs per camera, as
        ``observation.images.<cam>`` ``(B, T, 3, H, W)``; None = one image (B, 3, H, W). World models that
        learn to predict future frames set this (lerobot's ``observation_delta_indices``)."""
        return None

    @property
    def camera_names(self) -> tuple[str, ...]:
        """Cameras the backend reads, as in ``observation.images.<cam>``."""
        return ()

    # --- running it --------------------------------------------------------------------------
    @abc.abstractmethod
    def infer(self, batch: Batch) -> RFMOutput:
        """One inference call: chunk + tokens (+ latent) from one backbone pass. No gradients."""

    @abc.abstractmethod
    def training_loss(self, batch: Batch) -> torch.Tensor:
        """The backend's own stage-1 loss on a batch with ``"action"`` ``(B, H_a, A)``; scalar."""

    @abc.abstractmethod
    def make_fake_batch(
        self, batch_size: int = 1, *, with_actions: bool = False, seed: int = 0
    ) -> dict[str, Any]:
        """A random batch with the right keys and shapes (tests, benchmarks, ``fp2 inspect``)."""

    # --- persistence -------------------------------------------------------------------------
    @abc.abstractmethod
    def save(self, directory: str | os.PathLike[str]) -> None:
        """Write weights + config to a local directory (atomic)."""

    @classmethod
    @abc.abstractmethod
    def load(cls, directory: str | os.PathLike[str]) -> RFMBackend:
        """Load from a local directory written by :meth:`save` (never needs the hub)."""

    def eval(self) -> RFMBackend:
        self.module.eval()
        return self

    def freeze(self) -> RFMBackend:
        """Freeze all parameters (the RFM stays frozen after stage 1)."""
        for p in self.module.parameters():
            p.requires_grad_(False)
        return self.eval()

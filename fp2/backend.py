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
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import torch

from fp2.config import ConfigError
from fp2.errors import FP2Error

Batch = Mapping[str, Any]


@contextmanager
def seeded(seed: int | None, device: torch.device) -> Iterator[None]:
    """Run with torch's generator(s) for ``device`` seeded and restored afterwards (building a random model,
    seeded inference noise); a no-op for ``None``."""
    if seed is None:
        yield
        return
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        torch.manual_seed(seed)  # seeds the CPU and every CUDA generator
        yield


def check_checkpoint_args(owner: str, checkpoint: object, *, tiny: bool, fixed: Iterable[str] = ()) -> None:
    """For a backend's ``create(checkpoint=...)``: the checkpoint fixes the config, so ``tiny`` (and the
    config ``fixed`` overrides, where ``load`` takes none) are a :class:`ConfigError` naming what to drop."""
    drop = (["tiny=True"] if tiny else []) + sorted(fixed)
    if drop:
        raise ConfigError(f"{owner}.create: checkpoint {checkpoint} fixes the config; drop {', '.join(drop)}")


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


@dataclass(frozen=True)
class BackendInfo:
    """What a backend *is*, in one record (a backend returns it from :attr:`RFMBackend.info`).

    Attributes:
        token_dim: D of the contextual tokens.
        chunk_length: H_a, the number of actions in one chunk.
        action_period_s: seconds between chunk entries.
        action_layout: layout of one action vector.
        lora_targets: module-name suffixes ``peft.LoraConfig(target_modules=...)`` wraps (empty: no LoRA).
        cameras: cameras the backend reads, as in ``observation.images.<cam>``.
        training_clip_offsets_s: times (s, from the current frame) of the image clip
            :meth:`RFMBackend.training_loss` needs per camera, as ``observation.images.<cam>``
            ``(B, T, 3, H, W)``; None = one image ``(B, 3, H, W)``. World models that learn to predict future
            frames set this (lerobot's ``observation_delta_indices``).
        reads_wrench: the backend reads the measured wrench ``observation.wrench`` (B, 6) as an input: a
            force-aware RFM (the toy's ``wrench_token``, as ForceVLA / TA-VLA feed it).
    """

    token_dim: int
    chunk_length: int
    action_period_s: float
    action_layout: ActionLayout = TCP_POSE_QUAT_GRIPPER
    lora_targets: tuple[str, ...] = ()
    cameras: tuple[str, ...] = ()
    training_clip_offsets_s: tuple[float, ...] | None = None
    reads_wrench: bool = False

    def __post_init__(self) -> None:
        for name in ("token_dim", "chunk_length"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"BackendInfo.{name}: expected an int >= 1, got {value!r}")
        if not self.action_period_s > 0:
            raise ValueError(f"BackendInfo.action_period_s: expected > 0 s, got {self.action_period_s!r}")
        for name in ("lora_targets", "cameras"):
            value = getattr(self, name)
            if not isinstance(value, tuple) or not all(isinstance(v, str) for v in value):
                raise ValueError(f"BackendInfo.{name}: expected a tuple of str, got {value!r}")


class RFMBackend(abc.ABC):
    """A frozen-able RFM behind FP2. Subclass this in an adapter plugin.

    A subclass sets ``name``, stores its torch model in ``self._module`` (or assigns ``self.module``), returns
    a :class:`BackendInfo` from :attr:`info` and implements :meth:`infer`, :meth:`training_loss`,
    :meth:`make_fake_batch`, :meth:`save` and :meth:`load`; :meth:`fit_normalization` is optional.

    LoRA persistence is the core's, not the subclass's: :meth:`save` is always called with the plain model
    in ``self.module`` (a peft adapter's LoRA layers are swapped out for the call) and the adapter is written
    beside it in ``<dir>/adapter/`` (peft's format); :meth:`load` re-attaches that adapter. A subclass saves
    and loads only its own model (:func:`fp2.lora.persist_lora` wraps both when the subclass is defined).
    """

    name: str = "backend"
    num_forward_calls: int = 0
    """Backbone passes run so far; adapters increment it once per backbone pass (``fp2 inspect`` checks
    that one :meth:`infer` costs exactly one)."""

    checkpoint_path: str | None = None
    """The local checkpoint this backend was loaded from (recorded as a LoRA adapter's base)."""

    _module: torch.nn.Module

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        from fp2.lora import persist_lora

        persist_lora(cls)

    load_takes_overrides: bool = False
    """Whether :meth:`load` takes config overrides (e.g. runtime fields) that ``create(checkpoint=...)``
    passes on; False: a checkpoint fixes the whole config and overrides with it are an error."""

    # --- construction --------------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        checkpoint: str | os.PathLike[str] | None = None,
        tiny: bool = False,
        seed: int = 0,
        **overrides: Any,
    ) -> RFMBackend:
        """What a plugin's factory calls: :meth:`load` ``checkpoint`` (a local directory), else a random model
        from :meth:`build_random` (``tiny``: a small one for tests and ``--tiny``) with torch's RNG seeded
        from ``seed``. ``overrides`` are config fields."""
        if checkpoint is not None:
            fixed = () if cls.load_takes_overrides else overrides
            check_checkpoint_args(cls.__name__, checkpoint, tiny=tiny, fixed=fixed)
            return cls.load(checkpoint, **overrides)
        with seeded(seed, torch.device("cpu")):
            return cls.build_random(tiny=tiny, **overrides)

    @classmethod
    def build_random(cls, *, tiny: bool, **overrides: Any) -> RFMBackend:
        """A random model (torch's RNG is seeded by :meth:`create`); a backend built by :meth:`create`
        without a checkpoint implements it."""
        raise NotImplementedError(f"{cls.__name__}.build_random: this backend loads only from a checkpoint")

    # --- what the model is -------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def info(self) -> BackendInfo:
        """Token width, chunk length and period, action layout, LoRA targets, cameras."""

    @property
    def module(self) -> torch.nn.Module:
        """The torch module stage 1 trains: the backend's model, or its peft wrapper once LoRA-adapted."""
        return self._module

    @module.setter
    def module(self, module: torch.nn.Module) -> None:
        from fp2.lora import unwrap

        current = getattr(self, "_module", None)
        if current is not None and not isinstance(unwrap(module), type(unwrap(current))):
            expected = type(unwrap(current)).__name__
            raise TypeError(
                f"{type(self).__name__}.module: expected a {expected} or its peft wrapper, "
                f"got {type(module).__name__}"
            )
        self._module = module
        self._module_changed()

    def _module_changed(self) -> None:  # noqa: B027 (an optional hook, empty by default)
        """Called after :attr:`module` is replaced (e.g. by the peft wrapper); re-attach hooks here."""

    @property
    def model(self) -> torch.nn.Module:
        """The backend's own model (inside the peft wrapper when LoRA-adapted)."""
        from fp2.lora import unwrap

        return unwrap(self._module)

    @property
    def device(self) -> torch.device:
        return next(self._module.parameters()).device

    def to(self, device: str | torch.device) -> RFMBackend:
        self._module.to(device)
        return self

    # Shorthands for the fields of :attr:`info`.
    @property
    def token_dim(self) -> int:
        return self.info.token_dim

    @property
    def chunk_length(self) -> int:
        return self.info.chunk_length

    @property
    def action_period_s(self) -> float:
        return self.info.action_period_s

    @property
    def action_layout(self) -> ActionLayout:
        return self.info.action_layout

    @property
    def lora_target_modules(self) -> tuple[str, ...]:
        return self.info.lora_targets

    @property
    def camera_names(self) -> tuple[str, ...]:
        return self.info.cameras

    @property
    def training_clip_offsets_s(self) -> tuple[float, ...] | None:
        return self.info.training_clip_offsets_s

    # --- normalisation (optional) --------------------------------------------------------------
    def fit_normalization(
        self,
        state: torch.Tensor,
        action: torch.Tensor,
        action_is_pad: torch.Tensor | None = None,
        wrench: torch.Tensor | None = None,
    ) -> Any:
        """Set data-dependent normalisers from demonstrations before stage 1 trains a fresh model.

        ``state (N, P)``, ``action (N, H_a, A)``, ``action_is_pad (N, H_a)`` bool, ``wrench (N, 6)`` (N, N·m).
        Stage 1 calls it when it builds the model itself (no ``--base``) or when :attr:`needs_normalization`
        says a loaded base lacks statistics for FP2's layout. The default does nothing (no normalisers).
        """
        return None

    @property
    def needs_normalization(self) -> bool:
        """True when the model has no statistics for FP2's action layout yet (e.g. a lerobot checkpoint
        trained on another action space); stage 1 then calls :meth:`fit_normalization` even on a base."""
        return False

    # --- running it --------------------------------------------------------------------------
    @contextmanager
    def inference(self) -> Iterator[None]:
        """For one :meth:`infer`: eval mode (no dropout) and ``torch.inference_mode``; the module's mode is
        restored afterwards. Clone what leaves it (stages 2-3 train on cached tokens, and inference tensors
        cannot be saved for backward)."""
        was_training = self._module.training
        self._module.eval()
        try:
            with torch.inference_mode():
                yield
        finally:
            self._module.train(was_training)

    def output(
        self,
        actions: torch.Tensor,
        tokens: torch.Tensor,
        token_mask: torch.Tensor | None = None,
        action_latent: torch.Tensor | None = None,
        *,
        action_start_s: float | None = None,
    ) -> RFMOutput:
        """This backend's :class:`RFMOutput` (its period and name); ``token_mask`` None: every token valid."""
        if token_mask is None:
            token_mask = torch.ones(tokens.shape[:2], dtype=torch.bool, device=tokens.device)
        return RFMOutput(
            actions=actions,
            action_period_s=self.action_period_s,
            tokens=tokens,
            token_mask=token_mask,
            _action_latent=action_latent,
            backend=self.name,
            action_start_s=action_start_s,
        )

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
        """Write the model's weights + config to a local directory (atomic). ``self.module`` is the plain
        model here (see the class docstring: a LoRA adapter is the core's to save)."""

    @classmethod
    @abc.abstractmethod
    def load(cls, directory: str | os.PathLike[str]) -> RFMBackend:
        """Load from a local directory written by :meth:`save` (never needs the hub); the core attaches
        ``<dir>/adapter/`` afterwards when there is one."""

    def eval(self) -> RFMBackend:
        self.module.eval()
        return self

    def freeze(self) -> RFMBackend:
        """Freeze all parameters (the RFM stays frozen after stage 1)."""
        for p in self.module.parameters():
            p.requires_grad_(False)
        return self.eval()

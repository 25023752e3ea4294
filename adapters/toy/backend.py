"""ToyBackend: the toy RFM behind FP2's backend contract (tests, quick start, the worked adapter example).

One :meth:`ToyBackend.infer` call runs the backbone once and returns the chunk, the contextual tokens
with their mask and the action latent. Checkpoints use :mod:`fp2.checkpoint` (type ``fp2.toy_rfm``);
a LoRA-adapted backend additionally stores its adapter in peft's format under ``<dir>/adapter`` (the core's
:func:`fp2.lora.persist_lora` does that).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from fp2 import batch as batch_io
from fp2 import lora
from fp2.backend import BackendInfo, Batch, RFMOutput
from fp2.batch import BatchError
from fp2.checkpoint import Checkpoint, CheckpointError, load_state_strict
from fp2.config_backend import ConfigBackend
from fp2_adapters.toy.config import ToyRFMConfig, tiny_config
from fp2_adapters.toy.fake_batch import fake_tcp_batch
from fp2_adapters.toy.model import WRENCH_DIM, ToyVLA
from fp2_adapters.toy.pose_delta import compute_normalization
from fp2_adapters.toy.tokenizer import HashedWordTokenizer

CHECKPOINT_TYPE = "fp2.toy_rfm"
LORA_TARGET_MODULES = ("q_proj", "k_proj", "v_proj", "o_proj", "fc1", "fc2")


class ToyBackend(ConfigBackend):
    """The toy RFM. Build it with :meth:`create` (a random model: :func:`tiny_config` if ``tiny``, else
    :class:`ToyRFMConfig`, with config overrides; or ``checkpoint=DIR``); ``module`` is the :class:`ToyVLA`
    (or its peft wrapper)."""

    name = "toy"
    config_class = ToyRFMConfig
    checkpoint_type = CHECKPOINT_TYPE

    def __init__(
        self, config: ToyRFMConfig, model: ToyVLA | None = None, *, checkpoint_path: str | None = None
    ) -> None:
        self.config = config
        self.tokenizer = HashedWordTokenizer(config.vocab_size, config.max_instruction_tokens)
        self._module: nn.Module = model if model is not None else ToyVLA(config)
        self.checkpoint_path = checkpoint_path

    @classmethod
    def default_config(cls, tiny: bool) -> ToyRFMConfig:
        return tiny_config() if tiny else ToyRFMConfig()

    # --- what the model is -------------------------------------------------------------------
    @property
    def info(self) -> BackendInfo:
        c = self.config
        return BackendInfo(
            token_dim=c.d_model,
            chunk_length=c.chunk_length,
            action_period_s=c.action_period_s,
            lora_targets=LORA_TARGET_MODULES,
            cameras=tuple(c.cameras),
            reads_wrench=c.wrench_token,
        )

    @property
    def vla(self) -> ToyVLA:
        """The ToyVLA itself (inside the peft wrapper when LoRA-adapted)."""
        return self.model  # type: ignore[return-value]

    @property
    def num_tokens(self) -> int:
        return self.config.num_tokens

    @property
    def num_forward_calls(self) -> int:  # type: ignore[override]
        """Backbone forward passes so far (``fp2 inspect`` checks one per :meth:`infer`)."""
        return self.vla.num_forward_calls

    # --- normalisation -----------------------------------------------------------------------
    def set_normalization(self, **stats: torch.Tensor) -> None:
        """See :meth:`ToyVLA.set_normalization`."""
        self.vla.set_normalization(**stats)

    def fit_normalization(
        self,
        state: torch.Tensor,
        action: torch.Tensor,
        action_is_pad: torch.Tensor | None = None,
        wrench: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Set the normalisers from data: ``state (N, 8)``, ``action (N, H_a, 8)``, ``wrench (N, 6)``."""
        wrench = wrench if self.config.wrench_token else None
        stats = compute_normalization(state, action, action_is_pad, wrench)
        self.set_normalization(**stats)
        return stats

    # --- inputs ------------------------------------------------------------------------------
    def _inputs(self, batch: Batch) -> dict[str, torch.Tensor]:
        """Validate and convert a lerobot-style batch into :meth:`ToyVLA.forward` arguments."""
        device, size = self.device, self.config.image_size
        state = batch_io.tcp_state(batch, backend=self.name)
        b = state.shape[0]
        images = []
        for cam in self.config.cameras:
            img = batch_io.unit_float(batch_io.camera_image(batch, cam, b, backend=self.name).to(device))
            if img.shape[-2:] != (size, size):
                img = F.interpolate(img, (size, size), mode="bilinear", align_corners=False, antialias=True)
            images.append(img)
        ids, mask = self.tokenizer(batch_io.instructions(batch, b, backend=self.name))
        inputs = {
            "images": torch.stack(images, dim=1),
            "state": state.to(device),
            "instruction_ids": ids.to(device),
            "instruction_mask": mask.to(device),
        }
        if self.config.wrench_token:
            expected = "(B, 6) force N + torque N·m, needed because wrench_token=True"
            wrench = batch_io.tensor(batch, "observation.wrench", expected, backend=self.name)
            if wrench.shape != (b, WRENCH_DIM):
                raise BatchError(
                    f"toy backend: 'observation.wrench' must be ({b}, 6), got {tuple(wrench.shape)}"
                )
            inputs["wrench"] = wrench.to(device, torch.float32)
        return inputs

    # --- running it --------------------------------------------------------------------------
    def infer(self, batch: Batch) -> RFMOutput:
        """One backbone pass → chunk ``(B, H_a, 8)``, tokens ``(B, S, D)``, mask ``(B, S)``, latent
        ``(B, H_a, D)``.

        Runs in eval mode (no dropout) whatever the module's mode, and restores the mode afterwards. The
        forward runs under ``torch.inference_mode``; the returned tensors are ordinary (cloned) tensors, so
        stage 2/3 can feed cached tokens to modules being trained (inference tensors cannot be saved for
        backward).
        """
        inputs = self._inputs(batch)
        with self.inference():
            out = self._module(**inputs)
        return self.output(
            out.actions.clone(),
            out.tokens.clone(),
            out.token_mask.clone(),
            out.action_latent.clone(),
            action_start_s=0.0,  # trained on chunks sampled from the observation's own frame on
        )

    def training_loss(self, batch: Batch) -> torch.Tensor:
        """MSE (or L1, ``pose_loss``) on normalised pose deltas + BCE on the gripper, over non-padded steps.

        ``batch["action"]`` is ``(B, H_a, 8)`` absolute TCP targets; ``batch["action_is_pad"]`` ``(B, H_a)``
        bool (lerobot ``delta_timestamps``) excludes padded steps.
        """
        inputs = self._inputs(batch)
        b = inputs["state"].shape[0]
        action, valid = batch_io.action_chunk(batch, b, self.chunk_length, backend=self.name)
        action, valid = action.to(self.device), valid.to(self.device)
        out = self._module(**inputs)
        target_delta, target_gripper = self.vla.encode_target(inputs["state"], action)
        weight = valid.float()
        count = weight.sum().clamp_min(1.0)
        error = out.delta_normalized - target_delta
        per_step = error.abs() if self.config.pose_loss == "l1" else error.square()
        pose = (per_step.mean(-1) * weight).sum() / count
        grip = F.binary_cross_entropy_with_logits(
            out.gripper_logit, target_gripper.clamp(0.0, 1.0), reduction="none"
        )
        return pose + (grip * weight).sum() / count

    def make_fake_batch(
        self, batch_size: int = 1, *, with_actions: bool = False, seed: int = 0
    ) -> dict[str, Any]:
        """Random images, a plausible TCP state and wrench, an instruction; optionally a smooth chunk."""
        c = self.config
        return fake_tcp_batch(self, c.image_size, batch_size, with_actions=with_actions, seed=seed)

    # --- persistence (the checkpoint: :class:`~fp2.config_backend.ConfigBackend`'s) ------------
    def checkpoint_stats(self) -> dict[str, torch.Tensor]:
        return self.vla.stats()

    @classmethod
    def from_checkpoint(cls, config: ToyRFMConfig, checkpoint: Checkpoint, directory: Path) -> ToyBackend:
        backend = cls(config)
        load_state_strict(backend.vla, checkpoint.state_dict, where=str(directory))
        own = backend.vla.stats()
        if set(checkpoint.stats) != set(own):
            raise CheckpointError(
                f"checkpoint {directory}: stats.safetensors has {sorted(checkpoint.stats)}, "
                f"expected {sorted(own)}"
            )
        try:
            backend.set_normalization(**checkpoint.stats)
        except ValueError as e:
            raise CheckpointError(f"checkpoint {directory}: {e}") from e
        return backend


def apply_lora(backend: ToyBackend, rank: int = 8, alpha: float = 16, dropout: float = 0.0) -> ToyBackend:
    """LoRA on every attention and MLP linear of the toy RFM (see :func:`fp2.lora.apply_lora`)."""
    return lora.apply_lora(backend, rank=rank, alpha=alpha, dropout=dropout)


__all__ = ["CHECKPOINT_TYPE", "BatchError", "ToyBackend", "apply_lora"]

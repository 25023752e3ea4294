"""LawamBackend: the LaWAM-style world-action model behind FP2's backend contract.

One :meth:`LawamBackend.infer` runs :class:`~fp2_adapters.lawam.model.LawamModel` once (frozen encoder →
latent world model → action expert) and returns the chunk, the contextual tokens (current visual +
instruction + predicted subgoal) with their mask and the action-expert latent. Actions use
:class:`~fp2_adapters.groot.tcp_codec.TcpDeltaCodec` (pose deltas from the current TCP pose), the instruction
the project's :class:`~fp2_adapters.toy.tokenizer.HashedWordTokenizer`.

Stage-1 loss = action loss (MSE on normalised pose deltas + BCE on the gripper, padded steps excluded)
+ ``world_model_weight`` × latent world-model loss: MSE between the predicted future features and the
frozen encoder's (LayerNorm-standardised) features of ``next_observation.images.<cam>`` — the frame
``future_offset_s`` ahead. Batches without those keys train the action term only.

Checkpoint (:mod:`fp2.checkpoint`, type ``fp2.lawam``): ``config.json``, ``model.safetensors`` (everything but
the encoder), ``stats.safetensors`` (codec), ``encoder/`` (transformers ``save_pretrained`` layout) and, when
LoRA-adapted, ``adapter/`` in peft's format. LoRA targets: the world model's and action expert's linears.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from fp2 import batch as batch_io
from fp2.backend import BackendInfo, Batch, RFMOutput
from fp2.checkpoint import Checkpoint, CheckpointError, load_state_strict
from fp2.config_backend import ConfigBackend
from fp2_adapters.groot.tcp_codec import CodecNormalization, TcpDeltaCodec
from fp2_adapters.lawam.config import LawamConfig, tiny_config
from fp2_adapters.lawam.encoder import FrozenVisualEncoder
from fp2_adapters.lawam.model import LawamModel
from fp2_adapters.toy.fake_batch import fake_tcp_batch
from fp2_adapters.toy.tokenizer import HashedWordTokenizer

CHECKPOINT_TYPE = "fp2.lawam"
ENCODER_DIR = "encoder"
LORA_TARGET_MODULES = ("to_q", "to_k", "to_v", "to_out", "ff_in", "ff_out")
NEXT_PREFIX = "next_observation.images."


class LawamBackend(CodecNormalization, ConfigBackend):
    """The LaWAM-style backend. Build it with :meth:`create` (``tiny_config()`` if ``tiny``, else
    :class:`LawamConfig`, with config overrides; the world model and expert are drawn from ``seed``, the
    encoder is random or loaded from ``encoder_path``, a local transformers ``save_pretrained`` directory);
    ``module`` is the :class:`LawamModel` (or its peft wrapper)."""

    name = "lawam"
    config_class = LawamConfig
    checkpoint_type = CHECKPOINT_TYPE

    def __init__(self, config: LawamConfig, model: LawamModel, *, checkpoint_path: str | None = None) -> None:
        self.config = config
        self.tokenizer = HashedWordTokenizer(config.vocab_size, config.max_instruction_tokens)
        self.codec = TcpDeltaCodec(config.chunk_length)
        self._module: nn.Module = model
        self.checkpoint_path = checkpoint_path

    @classmethod
    def default_config(cls, tiny: bool) -> LawamConfig:
        return tiny_config() if tiny else LawamConfig()

    @classmethod
    def build(cls, config: LawamConfig) -> LawamBackend:
        encoder = FrozenVisualEncoder(config.encoder, config.image_size, config.encoder_path)
        return cls(config, LawamModel(config, encoder))

    # --- what the model is -----------------------------------------------------------------------
    @property
    def info(self) -> BackendInfo:
        c = self.config
        return BackendInfo(
            c.d_model,
            c.chunk_length,
            c.action_period_s,
            lora_targets=LORA_TARGET_MODULES,
            cameras=tuple(c.cameras),
        )

    @property
    def num_forward_calls(self) -> int:  # type: ignore[override]
        """Full model passes (encoder → world model → expert) so far, inference and training."""
        return self.model.num_forward_calls

    @property
    def num_tokens(self) -> int:
        return self.config.num_tokens

    # --- inputs ----------------------------------------------------------------------------------
    def _camera_stack(self, batch: Batch, b: int, prefix: str) -> torch.Tensor:
        images = []
        for cam in self.config.cameras:
            if prefix == NEXT_PREFIX:
                img = batch_io.tensor(batch, f"{prefix}{cam}", "(B, 3, H, W) future frame", backend=self.name)
                if img.ndim != 4 or img.shape[0] != b or img.shape[1] != 3:
                    raise batch_io.BatchError(
                        f"lawam backend: '{prefix}{cam}' must be ({b}, 3, H, W), got {tuple(img.shape)}"
                    )
            else:
                img = batch_io.camera_image(batch, cam, b, backend=self.name)
            images.append(batch_io.unit_float(img))
        size = self.config.image_size
        images = [
            F.interpolate(x, (size, size), mode="bilinear", antialias=True)
            if x.shape[-2:] != (size, size)
            else x
            for x in images
        ]
        return torch.stack(images, dim=1).to(self.device)

    def model_inputs(self, batch: Batch) -> dict[str, torch.Tensor]:
        """The keyword arguments :meth:`LawamModel.forward` receives for ``batch``."""
        state = batch_io.tcp_state(batch, backend=self.name)
        b = state.shape[0]
        ids, mask = self.tokenizer(batch_io.instructions(batch, b, backend=self.name))
        device = self.device
        return {
            "images": self._camera_stack(batch, b, "observation.images."),
            "state_normalized": self.codec.encode_state(state.cpu()).to(device),
            "instruction_ids": ids.to(device),
            "instruction_mask": mask.to(device),
        }

    # --- running it ------------------------------------------------------------------------------
    def infer(self, batch: Batch) -> RFMOutput:
        """One model pass → chunk ``(B, H_a, 8)``, tokens ``(B, 2·N_v + L, d)``, mask, latent ``(B, H_a, d)``.
        Eval mode for the call (the module's mode is restored); outputs are ordinary tensors."""
        state = batch_io.tcp_state(batch, backend=self.name)
        inputs = self.model_inputs(batch)
        with self.inference():
            out = self._module(**inputs)
        model_action = torch.cat(
            (out.delta_normalized, 2.0 * torch.sigmoid(out.gripper_logit[..., None]) - 1.0), -1
        )
        actions = self.codec.decode_action(state.to(model_action.device), model_action)
        return self.output(
            actions.clone(), out.tokens.clone(), out.token_mask.clone(), out.action_latent.clone()
        )

    def training_loss(self, batch: Batch) -> torch.Tensor:
        """Action loss + ``world_model_weight`` × latent world-model loss (see the module docstring)."""
        state = batch_io.tcp_state(batch, backend=self.name)
        b, h = state.shape[0], self.chunk_length
        action, valid = batch_io.action_chunk(batch, b, h, backend=self.name)
        inputs = self.model_inputs(batch)
        out = self._module(**inputs)
        target = self.codec.encode_action(state.cpu(), action.cpu()).to(self.device)
        weight = valid.to(self.device).float()
        count = weight.sum().clamp_min(1.0)
        pose = ((out.delta_normalized - target[..., :6]).square().mean(-1) * weight).sum() / count
        grip_target = ((target[..., 6] + 1.0) / 2.0).clamp(0.0, 1.0)
        grip = F.binary_cross_entropy_with_logits(out.gripper_logit, grip_target, reduction="none")
        loss = pose + (grip * weight).sum() / count
        future_keys = [f"{NEXT_PREFIX}{cam}" for cam in self.config.cameras]
        present = [k in batch for k in future_keys]
        if any(present) and not all(present):
            missing = [k for k, p in zip(future_keys, present, strict=True) if not p]
            raise batch_io.BatchError(
                f"lawam backend: the world-model loss needs every camera's future frame; missing {missing}"
            )
        if all(present) and self.config.world_model_weight > 0:
            with torch.no_grad():
                future = self.model.encode(self._camera_stack(batch, b, NEXT_PREFIX))
                future = F.layer_norm(future, future.shape[-1:])
            loss = loss + self.config.world_model_weight * F.mse_loss(out.future_features, future)
        return loss

    def make_fake_batch(
        self, batch_size: int = 1, *, with_actions: bool = False, seed: int = 0
    ) -> dict[str, Any]:
        """Random batch; ``with_actions`` adds a chunk and future frames ``next_observation.images.<cam>``."""
        batch = fake_tcp_batch(self, self.config.image_size, batch_size, with_actions=with_actions, seed=seed)
        if with_actions:
            g = torch.Generator().manual_seed(seed + 1)
            size = self.config.image_size
            for cam in self.config.cameras:
                batch[f"{NEXT_PREFIX}{cam}"] = torch.rand(batch_size, 3, size, size, generator=g)
        return batch

    # --- persistence (the checkpoint: :class:`~fp2.config_backend.ConfigBackend`'s + ``encoder/``) ------
    def checkpoint_state(self) -> dict[str, torch.Tensor]:
        return {k: v for k, v in self.model.state_dict().items() if not k.startswith("encoder.")}

    def checkpoint_stats(self) -> dict[str, torch.Tensor]:
        return self.codec.stats()

    def checkpoint_meta(self) -> dict[str, Any]:
        return {"encoder": ENCODER_DIR, **super().checkpoint_meta()}

    def checkpoint_files(self) -> dict[str, bytes]:
        return {f"{ENCODER_DIR}/{k}": v for k, v in self.model.encoder.files().items()}

    @classmethod
    def from_checkpoint(cls, config: LawamConfig, checkpoint: Checkpoint, directory: Path) -> LawamBackend:
        encoder_dir = directory / checkpoint.meta.get("encoder", ENCODER_DIR)
        encoder = FrozenVisualEncoder(config.encoder, config.image_size, encoder_dir)
        model = LawamModel(config, encoder)
        state = dict(checkpoint.state_dict)
        state.update({f"encoder.{k}": v for k, v in encoder.state_dict().items()})
        load_state_strict(model, state, where=str(directory))
        backend = cls(config, model)
        try:
            backend.codec.set_stats(**checkpoint.stats)
        except ValueError as e:
            raise CheckpointError(f"checkpoint {directory}: {e}") from e
        return backend


__all__ = ["CHECKPOINT_TYPE", "LORA_TARGET_MODULES", "LawamBackend"]

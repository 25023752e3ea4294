"""ToyBackend: the toy RFM behind FP2's backend contract (tests, quick start, the worked adapter example).

One :meth:`ToyBackend.infer` call runs the backbone once and returns the chunk, the contextual tokens
with their mask and the action latent. Checkpoints use :mod:`fp2.checkpoint` (type ``fp2.toy_rfm``);
a LoRA-adapted backend additionally stores its adapter in peft's format under ``<dir>/adapter`` (the core's
:func:`fp2.lora.persist_lora` does that).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from fp2 import lora
from fp2.backend import BackendInfo, Batch, RFMBackend, RFMOutput
from fp2.checkpoint import CheckpointError, load_state_strict, read_checkpoint, write_checkpoint
from fp2.config import ConfigError, config_from_dict, config_to_dict
from fp2_adapters.toy.config import ToyRFMConfig, tiny_config
from fp2_adapters.toy.model import WRENCH_DIM, ToyVLA
from fp2_adapters.toy.pose_delta import compute_normalization, delta_to_pose
from fp2_adapters.toy.tokenizer import HashedWordTokenizer

CHECKPOINT_TYPE = "fp2.toy_rfm"
LORA_TARGET_MODULES = ("q_proj", "k_proj", "v_proj", "o_proj", "fc1", "fc2")
_FAKE_TASKS = ("insert the peg", "flip the box", "wipe the curve", "insert the ev charger")


class BatchError(ValueError):
    """A batch given to the toy backend lacks a key or has the wrong shape; the message names the key."""


class ToyBackend(RFMBackend):
    """The toy RFM. Build it with :meth:`create`; ``module`` is the :class:`ToyVLA` (or its peft wrapper)."""

    name = "toy"

    def __init__(
        self, config: ToyRFMConfig, model: ToyVLA | None = None, *, checkpoint_path: str | None = None
    ) -> None:
        self.config = config
        self.tokenizer = HashedWordTokenizer(config.vocab_size, config.max_instruction_tokens)
        self._module: nn.Module = model if model is not None else ToyVLA(config)
        self.checkpoint_path = checkpoint_path

    @classmethod
    def create(
        cls, checkpoint: str | None = None, tiny: bool = False, seed: int = 0, **config_overrides: Any
    ) -> ToyBackend:
        """Load ``checkpoint`` (a local directory), else build a random model (``tiny_config()`` if
        ``tiny``) with ``config_overrides`` applied and weights drawn from ``seed``."""
        if checkpoint is not None:
            if config_overrides or tiny:
                raise ConfigError(
                    f"ToyBackend.create: checkpoint {checkpoint} fixes the config; drop tiny/overrides "
                    f"{sorted(config_overrides)}"
                )
            return cls.load(checkpoint)
        base = tiny_config() if tiny else ToyRFMConfig()
        values = {**config_to_dict(base), **config_overrides}
        config = config_from_dict(ToyRFMConfig, values, where="toy config")
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            return cls(config)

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
    def _tensor(self, batch: Batch, key: str, expected: str) -> torch.Tensor:
        if key not in batch:
            raise BatchError(
                f"toy backend: batch is missing {key!r} (expected {expected}); got keys {sorted(batch)}"
            )
        value = batch[key]
        if not isinstance(value, torch.Tensor):
            raise BatchError(
                f"toy backend: {key!r} must be a torch.Tensor {expected}, got {type(value).__name__}"
            )
        return value

    def _inputs(self, batch: Batch) -> dict[str, torch.Tensor]:
        """Validate and convert a lerobot-style batch into :meth:`ToyVLA.forward` arguments."""
        if not isinstance(batch, Mapping):
            raise BatchError(f"toy backend: batch must be a mapping of lerobot keys, not {type(batch)}")
        device, size = self.device, self.config.image_size
        state = self._tensor(batch, "observation.state", "(B, 8) TCP pose + gripper")
        if state.ndim != 2 or state.shape[1] != self.config.state_dim:
            raise BatchError(f"toy backend: 'observation.state' must be (B, 8), got {tuple(state.shape)}")
        b = state.shape[0]
        images = []
        for cam in self.config.cameras:
            key = f"observation.images.{cam}"
            img = self._tensor(batch, key, "(B, 3, H, W) float in [0, 1]")
            if img.ndim != 4 or img.shape[1] != 3 or img.shape[0] != b:
                raise BatchError(f"toy backend: {key!r} must be ({b}, 3, H, W) RGB, got {tuple(img.shape)}")
            img = img.to(device)
            img = img.float() / 255.0 if img.dtype == torch.uint8 else img.float()
            if img.shape[-2:] != (size, size):
                img = F.interpolate(img, (size, size), mode="bilinear", align_corners=False, antialias=True)
            images.append(img)
        if "task" not in batch:
            raise BatchError(f"toy backend: batch is missing 'task' ({b} instruction strings)")
        task = batch["task"]
        texts = [task] * b if isinstance(task, str) else list(task)
        if len(texts) != b or not all(isinstance(t, str) for t in texts):
            raise BatchError(f"toy backend: 'task' must be a str or {b} strings, got {task!r}")
        ids, mask = self.tokenizer(texts)
        inputs = {
            "images": torch.stack(images, dim=1),
            "state": state.to(device, torch.float32),
            "instruction_ids": ids.to(device),
            "instruction_mask": mask.to(device),
        }
        if self.config.wrench_token:
            expected = "(B, 6) force N + torque N·m, needed because wrench_token=True"
            wrench = self._tensor(batch, "observation.wrench", expected)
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
        was_training = self._module.training
        self._module.eval()
        try:
            with torch.inference_mode():
                out = self._module(**inputs)
        finally:
            self._module.train(was_training)
        return RFMOutput(
            actions=out.actions.clone(),
            action_period_s=self.action_period_s,
            tokens=out.tokens.clone(),
            token_mask=out.token_mask.clone(),
            _action_latent=out.action_latent.clone(),
            backend=self.name,
            action_start_s=0.0,  # trained on chunks sampled from the observation's own frame on
        )

    def training_loss(self, batch: Batch) -> torch.Tensor:
        """MSE (or L1, ``pose_loss``) on normalised pose deltas + BCE on the gripper, over non-padded steps.

        ``batch["action"]`` is ``(B, H_a, 8)`` absolute TCP targets; ``batch["action_is_pad"]`` ``(B, H_a)``
        bool (lerobot ``delta_timestamps``) excludes padded steps.
        """
        inputs = self._inputs(batch)
        h = self.chunk_length
        action = self._tensor(batch, "action", f"(B, {h}, 8) absolute TCP pose targets + gripper")
        b = inputs["state"].shape[0]
        if action.shape != (b, h, self.config.action_dim):
            raise BatchError(f"toy backend: 'action' must be ({b}, {h}, 8), got {tuple(action.shape)}")
        action = action.to(self.device, torch.float32)
        valid = torch.ones(b, h, dtype=torch.bool, device=self.device)
        if "action_is_pad" in batch:
            pad = self._tensor(batch, "action_is_pad", f"(B, {h}) bool")
            if pad.shape != (b, h):
                raise BatchError(f"toy backend: 'action_is_pad' must be ({b}, {h}), got {tuple(pad.shape)}")
            valid = ~pad.to(self.device, torch.bool)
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
        g = torch.Generator().manual_seed(seed)
        size, b, h = self.config.image_size, batch_size, self.chunk_length
        position = torch.tensor([0.5, 0.0, 0.3]) + 0.1 * torch.randn(b, 3, generator=g)
        quat = F.normalize(torch.randn(b, 4, generator=g), dim=-1)
        quat = torch.where(quat[:, :1] < 0, -quat, quat)
        state = torch.cat((position, quat, torch.rand(b, 1, generator=g)), dim=-1)
        batch: dict[str, Any] = {
            f"observation.images.{cam}": torch.rand(b, 3, size, size, generator=g)
            for cam in self.config.cameras
        }
        batch["observation.state"] = state
        wrench_scale = torch.tensor([5.0, 5.0, 5.0, 0.5, 0.5, 0.5])  # N, N·m
        batch["observation.wrench"] = torch.randn(b, WRENCH_DIM, generator=g) * wrench_scale
        batch["task"] = [_FAKE_TASKS[int(i)] for i in torch.randint(len(_FAKE_TASKS), (b,), generator=g)]
        if with_actions:
            d_pos = torch.cumsum(0.005 * torch.randn(b, h, 3, generator=g), dim=1)
            d_rot = torch.cumsum(0.02 * torch.randn(b, h, 3, generator=g), dim=1)
            gripper = (state[:, None, 7] + torch.cumsum(0.05 * torch.randn(b, h, generator=g), 1)).clamp(0, 1)
            batch["action"] = delta_to_pose(state, torch.cat((d_pos, d_rot), dim=-1), gripper)
            batch["action_is_pad"] = torch.zeros(b, h, dtype=torch.bool)
        return batch

    # --- persistence -------------------------------------------------------------------------
    def save(self, directory: str | os.PathLike[str]) -> None:
        """Atomic fp2 checkpoint (weights + stats + config); the core adds a LoRA adapter beside it."""
        write_checkpoint(
            directory,
            type=CHECKPOINT_TYPE,
            config=config_to_dict(self.config),
            state_dict=self.vla.state_dict(),
            stats=self.vla.stats(),
            meta={"base_checkpoint": self.checkpoint_path},
        )

    @classmethod
    def load(cls, directory: str | os.PathLike[str]) -> ToyBackend:
        d = Path(directory)
        ckpt = read_checkpoint(d, expected_type=CHECKPOINT_TYPE)
        try:
            config = config_from_dict(ToyRFMConfig, ckpt.config, where=f"{d}/config.json")
        except ConfigError as e:
            raise CheckpointError(f"checkpoint {d}: bad toy config: {e}") from e
        backend = cls(config, checkpoint_path=str(d.resolve()))
        load_state_strict(backend.vla, ckpt.state_dict, where=str(d))
        own = backend.vla.stats()
        if set(ckpt.stats) != set(own):
            raise CheckpointError(
                f"checkpoint {d}: stats.safetensors has {sorted(ckpt.stats)}, expected {sorted(own)}"
            )
        try:
            backend.set_normalization(**ckpt.stats)
        except ValueError as e:
            raise CheckpointError(f"checkpoint {d}: {e}") from e
        backend.eval()
        return backend


def apply_lora(backend: ToyBackend, rank: int = 8, alpha: float = 16, dropout: float = 0.0) -> ToyBackend:
    """LoRA on every attention and MLP linear of the toy RFM (see :func:`fp2.lora.apply_lora`)."""
    return lora.apply_lora(backend, rank=rank, alpha=alpha, dropout=dropout)


__all__ = ["CHECKPOINT_TYPE", "BatchError", "ToyBackend", "apply_lora"]

"""ExampleVla behind the FP2 backend contract: one ``infer`` call gives chunk, tokens, mask and latent.

The contract (:class:`fp2.backend.RFMBackend`): ``info`` (a :class:`~fp2.backend.BackendInfo`), ``infer``,
``training_loss``, ``make_fake_batch``, ``save``/``load`` of the plain model; ``fit_normalization`` is
optional. LoRA is FP2's: stage 1 wraps ``lora_targets``, and a LoRA adapter is saved beside ``save``'s
files and attached again by ``load`` without any code here.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F

from fp2.backend import TCP_POSE_QUAT_GRIPPER, BackendInfo, Batch, RFMBackend, RFMOutput
from fp2.checkpoint import CheckpointError, load_state_strict, read_checkpoint, write_checkpoint
from fp2.config import ConfigError, config_from_dict, config_to_dict
from fp2_example_vla.model import ExampleVlaConfig, ExampleVlaModel, tiny_config

CHECKPOINT_TYPE = "fp2_example_vla.backend"
LORA_TARGETS = ("q_proj", "k_proj", "v_proj", "o_proj")
"""Every attention projection: the token encoder's blocks and the action decoder."""


class ExampleVlaBackend(RFMBackend):
    name = "example_vla"

    def __init__(self, config: ExampleVlaConfig, model: ExampleVlaModel | None = None) -> None:
        self.config = config
        self._module = model if model is not None else ExampleVlaModel(config)

    @classmethod
    def create(
        cls, checkpoint: str | None = None, tiny: bool = False, seed: int = 0, **overrides: Any
    ) -> ExampleVlaBackend:
        """Load ``checkpoint`` (a directory :meth:`save` wrote), else a random model: the default config
        (``tiny_config()`` if ``tiny``) with ``overrides`` (config fields) applied, weights from ``seed``."""
        if checkpoint is not None:
            if tiny or overrides:
                raise ConfigError(
                    f"{cls.name} backend: checkpoint {checkpoint} fixes the config; drop tiny/overrides"
                )
            return cls.load(checkpoint)
        values = {**config_to_dict(tiny_config() if tiny else ExampleVlaConfig()), **overrides}
        config = config_from_dict(ExampleVlaConfig, values, where=f"{cls.name} config")
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            return cls(config)

    @property
    def info(self) -> BackendInfo:
        c = self.config
        return BackendInfo(
            token_dim=c.dim,
            chunk_length=c.chunk_length,
            action_period_s=c.action_period_s,
            action_layout=TCP_POSE_QUAT_GRIPPER,
            lora_targets=LORA_TARGETS,
            cameras=(c.camera,),
        )

    def _inputs(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        key = f"observation.images.{self.config.camera}"
        for k in (key, "observation.state"):
            if k not in batch:
                raise KeyError(f"example_vla backend: batch is missing {k!r}; got keys {sorted(batch)}")
        images = batch[key].to(self.device)
        images = images.float() / 255.0 if images.dtype == torch.uint8 else images.float()
        size = self.config.image_size
        if images.shape[-2:] != (size, size):
            images = F.interpolate(images, size=(size, size), mode="bilinear", align_corners=False)
        return images, batch["observation.state"].to(self.device, torch.float32)

    def infer(self, batch: Batch) -> RFMOutput:
        images, state = self._inputs(batch)
        self.num_forward_calls += 1
        model = self.model  # the ExampleVlaModel, also inside the peft wrapper
        was_training = model.training
        model.eval()
        try:
            with torch.inference_mode():
                tokens, mask = model.encode(images, state)
                actions, latent = model.decode_actions(tokens, mask, state)
        finally:
            model.train(was_training)
        return RFMOutput(  # clones: stages 2-3 train on cached tokens (no inference tensors)
            actions=actions.clone(),
            action_period_s=self.action_period_s,
            tokens=tokens.clone(),
            token_mask=mask.clone(),
            _action_latent=latent.clone(),
            backend=self.name,
        )

    def training_loss(self, batch: Batch) -> torch.Tensor:
        """L1 between the chunk and ``batch["action"]`` ``(B, H_a, 8)``, padded steps excluded."""
        images, state = self._inputs(batch)
        model = self.model
        tokens, mask = model.encode(images, state)
        actions, _ = model.decode_actions(tokens, mask, state)
        target = batch["action"].to(actions)
        error = (actions - target).abs().mean(-1)
        if "action_is_pad" not in batch:
            return error.mean()
        valid = (~batch["action_is_pad"].to(actions.device, torch.bool)).float()
        return (error * valid).sum() / valid.sum().clamp_min(1.0)

    def make_fake_batch(
        self, batch_size: int = 1, *, with_actions: bool = False, seed: int = 0
    ) -> dict[str, Any]:
        g = torch.Generator().manual_seed(seed)
        b, size = batch_size, self.config.image_size
        quat = F.normalize(torch.randn(b, 4, generator=g), dim=-1)
        state = torch.cat([0.1 * torch.randn(b, 3, generator=g), quat, torch.rand(b, 1, generator=g)], -1)
        batch: dict[str, Any] = {
            f"observation.images.{self.config.camera}": torch.rand(b, 3, size, size, generator=g),
            "observation.state": state,
            "task": ["do the task"] * b,
        }
        if with_actions:
            batch["action"] = state[:, None, :].repeat(1, self.chunk_length, 1)
            batch["action"][..., :3] += 0.01 * torch.randn(b, self.chunk_length, 3, generator=g)
            batch["action_is_pad"] = torch.zeros(b, self.chunk_length, dtype=torch.bool)
        return batch

    def save(self, directory: str | os.PathLike[str]) -> None:
        """Config + weights of the plain model (FP2 adds a LoRA adapter beside them)."""
        write_checkpoint(
            directory,
            type=CHECKPOINT_TYPE,
            config=config_to_dict(self.config),
            state_dict=self.model.state_dict(),
        )

    @classmethod
    def load(cls, directory: str | os.PathLike[str]) -> ExampleVlaBackend:
        d = Path(directory)
        ckpt = read_checkpoint(d, expected_type=CHECKPOINT_TYPE)
        try:
            config = config_from_dict(ExampleVlaConfig, ckpt.config, where=f"{d}/config.json")
        except (ConfigError, ValueError) as e:
            raise CheckpointError(f"checkpoint {d}: bad example_vla config ({e})") from e
        backend = cls(config)
        load_state_strict(backend.model, ckpt.state_dict, where=str(d))
        backend.checkpoint_path = str(d.resolve())
        backend.eval()
        return backend

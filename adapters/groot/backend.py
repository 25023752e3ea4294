"""GrootBackend: lerobot 0.6.1's GR00T N1.7 policy behind FP2's backend contract.

One :meth:`GrootBackend.infer` runs ``GrootPolicy.predict_action_chunk`` once: one Qwen3-VL backbone pass,
then ``num_inference_timesteps`` flow-matching steps of the DiT action head over the cached backbone features.
Forward hooks on the same call capture

- the contextual tokens: the backbone features ``(B, S, D)`` (``token_source="backbone"``) or the VL context
  the DiT cross-attends to (``"vl_context"``), with the backbone's attention mask ``(B, S)`` (False = left
  padding);
- the action-expert latent: the last DiT block's hidden states at the final denoising step, action positions
  only ``(B, H_a, D_dit)``.

``num_forward_calls`` counts backbone passes with a forward hook on ``GR00TN17.backbone`` (so it would see
a second pass if lerobot ever made one). Actions use :class:`~fp2_adapters.groot.tcp_codec.TcpDeltaCodec`.

LoRA targets (GR00T has no lerobot default): ``q_proj``/``v_proj`` of the Qwen3-VL text layers (the vision
tower's fused ``qkv`` is left alone) and ``to_q``/``to_k``/``to_v`` of every diffusers attention in the action
head (DiT cross/self-attention and the VL self-attention). The category-specific state/action projectors are
not ``nn.Linear`` and stay frozen under LoRA.

Checkpoint directory (``save``): lerobot's layout (``config.json`` type ``groot`` + ``model.safetensors``,
base weights), ``fp2/`` (an :mod:`fp2.checkpoint` of type ``fp2.groot``: backend/model/backbone configs and
the codec statistics), ``tokenizer/`` and, when LoRA-adapted, ``adapter/`` in peft's format.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from torch import nn

from fp2 import batch as batch_io
from fp2.backend import BackendInfo, Batch, RFMOutput, seeded
from fp2.checkpoint import CheckpointError
from fp2.config import ConfigError, config_from_dict, config_to_dict
from fp2_adapters.groot.config import GrootBackendConfig, tiny_backend_config, tiny_model_configs
from fp2_adapters.groot.lerobot_saved import TOKENIZER_DIR
from fp2_adapters.groot.tcp_codec import MODEL_ACTION_DIM
from fp2_adapters.lerobot_policy import LerobotPolicyBackend
from fp2_adapters.toy.fake_batch import fake_tcp_batch

CHECKPOINT_TYPE = "fp2.groot"
LORA_TARGET_MODULES = ("q_proj", "v_proj", "to_q", "to_k", "to_v")


class GrootBackend(LerobotPolicyBackend):
    """GR00T N1.7 (lerobot) as an FP2 backend. Build it with :meth:`create` (``tiny=True``: a tiny random
    GR00T N1.7 offline; a checkpoint: see :meth:`load`); ``module`` is the ``GrootPolicy`` (or its peft
    wrapper). ``num_forward_calls`` counts Qwen3-VL backbone passes (inference and training)."""

    policy_type = "groot"
    config_class = GrootBackendConfig

    def __init__(
        self,
        config: GrootBackendConfig,
        policy: nn.Module,
        tokenizer: Any,
        model_config: dict[str, Any],
        backbone_config: dict[str, Any],
        *,
        checkpoint_path: str | None = None,
    ) -> None:
        from fp2_adapters.groot.inputs import GrootInputBuilder

        self.tokenizer = tokenizer
        self.model_config = dict(model_config)
        self.backbone_config = dict(backbone_config)
        super().__init__(config, policy, checkpoint_path=checkpoint_path)
        groot = self.policy._groot_model
        self.inputs = GrootInputBuilder(config, tokenizer, groot.backbone.model.config)

    # --- construction ----------------------------------------------------------------------------
    @classmethod
    def build_tiny(cls, **config_overrides: Any) -> GrootBackend:
        """``config_overrides`` set :class:`GrootBackendConfig` fields of :func:`tiny_backend_config`."""
        from fp2_adapters.groot.build import build_policy
        from fp2_adapters.groot.inputs import build_tiny_tokenizer

        config = config_from_dict(
            GrootBackendConfig,
            {**config_to_dict(tiny_backend_config()), **config_overrides},
            where="groot config",
        )
        model_config, backbone_config = tiny_model_configs(action_horizon=config.chunk_length)
        policy = build_policy(config, model_config, backbone_config)
        return cls(config, policy, build_tiny_tokenizer(), model_config, backbone_config)

    # --- what the model is -----------------------------------------------------------------------
    def _counted_module(self) -> nn.Module:
        return self.policy._groot_model.backbone

    @property
    def info(self) -> BackendInfo:
        return BackendInfo(
            token_dim=int(self.model_config["backbone_embedding_dim"]),
            chunk_length=self.config.chunk_length,
            action_period_s=self.config.action_period_s,
            lora_targets=LORA_TARGET_MODULES,
            cameras=tuple(self.config.cameras),
        )

    @property
    def num_tokens(self) -> int:
        """S: fixed prompt length (chat header, image tokens of every camera, instruction, end of turn)."""
        return self.inputs.sequence_length

    def to(self, device: str | torch.device) -> GrootBackend:
        self._module.to(device)
        self.policy.config.device = str(torch.device(device))
        return self

    # --- inputs ----------------------------------------------------------------------------------
    def model_inputs(self, batch: Batch) -> dict[str, torch.Tensor]:
        """The dict ``GrootPolicy.predict_action_chunk`` / ``GR00TN17.get_action`` receives for ``batch``."""
        state = batch_io.tcp_state(batch, backend=self.name)
        b = state.shape[0]
        from lerobot.policies.groot.utils import prepare_n1_7_language_batch

        texts = batch_io.instructions(batch, b, backend=self.name)
        texts = prepare_n1_7_language_batch(texts, b, formalize_language=self.config.formalize_language)
        images = [batch_io.camera_image(batch, cam, b, backend=self.name) for cam in self.config.cameras]
        input_ids, attention_mask = self.inputs.text(texts)
        max_state = int(self.model_config["max_state_dim"])
        state_in = torch.zeros(b, 1, max_state)
        state_in[:, 0, : state.shape[1]] = self.codec.encode_state(state.cpu())
        device = self.device
        out = {
            "input_ids": input_ids,
            "attention_mask": attention_mask,
            **self.inputs.images(images),
            "state": state_in,
            "embodiment_id": torch.full((b,), self.config.embodiment_id, dtype=torch.int32),
        }
        return {k: v.to(device) for k, v in out.items()}

    def _training_targets(self, batch: Batch, state: torch.Tensor) -> dict[str, torch.Tensor]:
        b, h = state.shape[0], self.chunk_length
        action, valid = batch_io.action_chunk(batch, b, h, backend=self.name)
        encoded = self.codec.encode_action(state.cpu(), action.cpu())  # (B, H_a, 7)
        horizon, width = int(self.model_config["action_horizon"]), int(self.model_config["max_action_dim"])
        target = torch.zeros(b, horizon, width)
        target[:, :h, :MODEL_ACTION_DIM] = encoded * valid[..., None]
        mask = torch.zeros(b, horizon, width)
        mask[:, :h, :MODEL_ACTION_DIM] = valid[..., None].float()
        return {"action": target.to(self.device), "action_mask": mask.to(self.device)}

    # --- running it ------------------------------------------------------------------------------
    @contextmanager
    def _capture(self) -> Iterator[dict[str, Any]]:
        groot = self.policy._groot_model
        head = groot.action_head
        found: dict[str, Any] = {}

        def on_backbone(_m: nn.Module, _a: Any, out: Any) -> None:
            found["backbone"] = out["backbone_features"]
            found["mask"] = out["backbone_attention_mask"]

        def on_vl_context(_m: nn.Module, _a: Any, out: torch.Tensor) -> None:
            found["vl_context"] = out

        def on_dit_block(_m: nn.Module, _a: Any, out: torch.Tensor) -> None:
            found["latent"] = out  # overwritten each denoising step: the last one stays

        with (  # torch's hook handles remove their hooks on exit
            groot.backbone.register_forward_hook(on_backbone),
            head.vl_self_attention.register_forward_hook(on_vl_context),
            head.model.transformer_blocks[-1].register_forward_hook(on_dit_block),
        ):
            yield found

    def infer(self, batch: Batch) -> RFMOutput:
        """One backbone pass → chunk ``(B, H_a, 8)``, tokens ``(B, S, D)``, mask ``(B, S)``, latent
        ``(B, H_a, D_dit)``. Eval mode for the call (the module's mode is restored); outputs are ordinary
        tensors (cloned out of inference mode)."""
        state = batch_io.tcp_state(batch, backend=self.name)
        inputs = self.model_inputs(batch)
        with self._capture() as found, self.inference(), seeded(self.config.noise_seed, self.device):
            model_action = self.policy.predict_action_chunk(inputs)
        h = self.chunk_length
        tokens = found["backbone"] if self.config.token_source == "backbone" else found["vl_context"]
        latent = found["latent"][:, -int(self.model_config["action_horizon"]) :][:, :h]
        actions = self.codec.decode_action(state.to(model_action.device), model_action[:, :h].clone())
        return self.output(
            actions.clone(), tokens.float().clone(), found["mask"].bool().clone(), latent.float().clone()
        )

    def training_loss(self, batch: Batch) -> torch.Tensor:
        """GR00T's flow-matching velocity MSE on the codec's normalised pose deltas + gripper; padded steps
        (``action_is_pad``) and padded action dims are masked out, as lerobot's N1.7 processor masks them."""
        state = batch_io.tcp_state(batch, backend=self.name)
        inputs = {**self.model_inputs(batch), **self._training_targets(batch, state)}
        loss, _ = self.policy.forward(inputs)
        return loss

    def make_fake_batch(
        self, batch_size: int = 1, *, with_actions: bool = False, seed: int = 0
    ) -> dict[str, Any]:
        return fake_tcp_batch(self, self.config.image_size, batch_size, with_actions=with_actions, seed=seed)

    # --- persistence -----------------------------------------------------------------------------
    def _fp2_config(self) -> dict[str, Any]:
        return {**super()._fp2_config(), "model": self.model_config, "backbone": self.backbone_config}

    def _save_extras(self, directory: Path) -> None:
        self.tokenizer.save_pretrained(str(directory / TOKENIZER_DIR))

    @classmethod
    def load(cls, directory: str | os.PathLike[str], **overrides: Any) -> GrootBackend:
        """Rebuild from :meth:`save`'s directory, or from one lerobot's ``save_pretrained`` wrote (see
        :mod:`~fp2_adapters.groot.lerobot_saved`), offline (no hub, no random init of the weights).

        ``overrides``: with ``fp2/`` only the runtime fields (``noise_seed``, ``use_bf16``,
        ``action_period_s``); without it any :class:`GrootBackendConfig` field lerobot's config does not fix
        (e.g. ``max_instruction_tokens``, ``token_source``)."""
        from fp2_adapters.groot import lerobot_saved
        from fp2_adapters.groot.build import build_policy, load_lerobot_weights, read_lerobot_config
        from fp2_adapters.lerobot_policy import FP2_DIR

        d = Path(directory)
        lerobot_config = read_lerobot_config(d)
        if (d / FP2_DIR).is_dir():
            allowed = {"noise_seed", "use_bf16", "action_period_s"}
            if set(overrides) - allowed:
                raise ConfigError(
                    f"GrootBackend.load: {sorted(set(overrides) - allowed)} are fixed by checkpoint {d}; "
                    f"only {sorted(allowed)} can be overridden"
                )
            config, fp2_config, stats = cls.read_fp2(d, overrides)
            try:
                model_config, backbone_config = fp2_config["model"], fp2_config["backbone"]
            except KeyError as e:
                raise CheckpointError(f"GR00T checkpoint {d}: invalid fp2 config (missing {e})") from e
        else:
            fixed = lerobot_saved.lerobot_backend_values(d, lerobot_config)
            if set(overrides) & set(fixed):
                raise ConfigError(
                    f"GrootBackend.load: {sorted(set(overrides) & set(fixed))} are fixed by {d}/config.json"
                )
            config, _, stats = cls.read_fp2(d, {**fixed, **overrides})
            model_config, backbone_config = lerobot_saved.lerobot_architecture(d, lerobot_config)
        lerobot_config.use_bf16 = config.use_bf16
        policy = build_policy(
            config, model_config, backbone_config, lerobot_config=lerobot_config, skip_init=True
        )
        load_lerobot_weights(policy, d)
        tokenizer = lerobot_saved.lerobot_tokenizer(d, model_config)
        backend = cls(config, policy, tokenizer, model_config, backbone_config, checkpoint_path=str(d))
        return backend.loaded(stats, d)


__all__ = ["CHECKPOINT_TYPE", "LORA_TARGET_MODULES", "GrootBackend"]

"""LingbotBackend: lerobot 0.6.1's LingBot-VA video-action world model behind FP2's backend contract.

LingBot-VA is a streaming model: one Wan2.2 dual-stream transformer denoises ``frame_chunk_size`` future
video latents (``num_inference_steps`` passes), then the chunk's actions (``action_num_inference_steps``
passes), writing both into a KV cache that later chunks attend to. FP2 calls it **statelessly**: every
:meth:`LingbotBackend.infer` sample is the first chunk of a fresh episode (reset → VAE-encode the current
frame → predict), so a chunk has ``(frame_chunk_size − 1) · action_per_frame`` actions (lerobot drops the
conditioning frame's). Feeding observed keyframes back into the cache between calls is not done.

What one call returns, from the same ``predict_action_chunk``:

- tokens ``(B, S, D)``: the last Wan block's hidden states on the pass with ``action_mode=False,
  update_cache=1`` — the final video step, where the fully denoised **predicted future frames** are committed
  to the KV cache (conditional half of the classifier-free-guidance batch). S = frames × latent patches,
  no padding (mask all True);
- the action-expert latent ``(B, H_a, D)``: the last block's hidden states on the action stream's committing
  pass, conditioning frame dropped.

``num_forward_calls`` counts those video commit passes — exactly one per sample and call; it is *the* pass
whose output is the tokens. All transformer calls (every denoising step, both streams, training) are in
``num_transformer_calls``. Actions use :class:`~fp2_adapters.groot.tcp_codec.TcpDeltaCodec` on channels 0–6
of LingBot-VA's 30-D action space. LoRA targets: ``to_q``/``to_k``/``to_v`` of every Wan self- and
cross-attention.

Checkpoint directory: lerobot's layout (``config.json`` type ``lingbot_va`` + ``model.safetensors``), ``fp2/``
(:mod:`fp2.checkpoint` type ``fp2.lingbot_va``: backend config + codec statistics), the frozen ``vae/``,
``text_encoder/``, ``tokenizer/`` when bundled (else ``wan_pretrained_path`` must be a local copy) and
``adapter/``.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from torch import nn

from fp2 import batch as batch_io
from fp2.backend import BackendInfo, Batch, RFMOutput, seeded
from fp2.checkpoint import CheckpointError
from fp2.config import ConfigError
from fp2_adapters.groot.quiet import quiet_hf
from fp2_adapters.groot.tcp_codec import MODEL_ACTION_DIM
from fp2_adapters.lerobot_wm.lingbot_config import (
    TEXT_TOKENS_FOR_TRAINING,
    LingbotBackendConfig,
    tiny_policy_kwargs,
)
from fp2_adapters.lerobot_wm.wan_backend import IMAGE_PREFIX, WanPolicyBackend
from fp2_adapters.lerobot_wm.wan_frozen import WanFrozenParts
from fp2_adapters.toy.fake_batch import fake_tcp_batch

CHECKPOINT_TYPE = "fp2.lingbot_va"
LORA_TARGET_MODULES = ("to_q", "to_k", "to_v")


def _policy_class() -> Any:
    from lerobot.policies.lingbot_va.modeling_lingbot_va import LingBotVAPolicy

    return LingBotVAPolicy


class LingbotBackend(WanPolicyBackend):
    """LingBot-VA (lerobot) as an FP2 backend. Build it with :meth:`create`; ``module`` is the
    ``LingBotVAPolicy`` (or its peft wrapper). ``num_forward_calls`` counts the video passes that commit the
    predicted frames (and give the tokens): one per sample per infer."""

    policy_type = "lingbot_va"
    config_class = LingbotBackendConfig

    def __init__(
        self,
        config: LingbotBackendConfig,
        policy: nn.Module,
        *,
        checkpoint_path: str | None = None,
        owns_frozen: bool = False,
    ) -> None:
        self._transformer_calls = 0
        super().__init__(config, policy, checkpoint_path=checkpoint_path, owns_frozen=owns_frozen)
        pcfg = self.policy.config
        for key in pcfg.obs_cam_keys:
            if not key.startswith(IMAGE_PREFIX):
                raise ConfigError(
                    f"LingBot-VA obs_cam_keys: {key!r} is not an 'observation.images.<cam>' key"
                )
        if (
            max(pcfg.used_action_channel_ids) >= pcfg.action_dim
            or len(pcfg.used_action_channel_ids) < MODEL_ACTION_DIM
        ):
            raise ConfigError(
                f"LingBot-VA used_action_channel_ids={pcfg.used_action_channel_ids}: FP2 needs "
                f">= {MODEL_ACTION_DIM} "
                f"channels < action_dim={pcfg.action_dim} (pose delta + gripper)"
            )

    # --- construction ----------------------------------------------------------------------------
    @classmethod
    def _tiny_policy(cls, cameras: tuple[str, ...]) -> nn.Module:
        from lerobot.configs import FeatureType, PolicyFeature
        from lerobot.policies.lingbot_va.configuration_lingbot_va import LingBotVAConfig

        from fp2_adapters.lerobot_wm.wan_frozen import build_tiny_parts, lingbot_frozen, torch_dtype

        kwargs = tiny_policy_kwargs(cameras)
        size = (3, kwargs["height"], kwargs["width"])
        pcfg = LingBotVAConfig(
            **kwargs,
            device="cpu",
            input_features={
                key: PolicyFeature(type=FeatureType.VISUAL, shape=size) for key in kwargs["obs_cam_keys"]
            },
        )
        policy_cls = _policy_class()  # imports diffusers, so quiet_hf() below can quiet it
        with quiet_hf():
            policy = policy_cls(pcfg)
            policy._frozen = lingbot_frozen(build_tiny_parts(torch_dtype(pcfg.dtype), pcfg.text_dim), pcfg)
        return policy.eval()

    # --- what the model is -----------------------------------------------------------------------
    def _counted_module(self) -> nn.Module:
        return self.policy.transformer

    def _count(self, kwargs: dict[str, Any]) -> None:
        self._transformer_calls += 1
        if not kwargs.get("action_mode", False) and kwargs.get("update_cache", 0) == 1:
            self._forward_passes += 1  # the video pass that commits the predicted frames

    @property
    def parts(self) -> WanFrozenParts:
        from fp2_adapters.lerobot_wm.wan_frozen import lingbot_parts

        self.policy._ensure_frozen_modules()
        return lingbot_parts(self.policy._frozen)

    def _frozen_source(self) -> str | None:
        return self.policy.config.wan_pretrained_path

    @property
    def num_transformer_calls(self) -> int:
        """Every transformer call: all denoising steps of both streams, KV feedback, training."""
        return self._transformer_calls

    @property
    def info(self) -> BackendInfo:
        pcfg = self.policy.config
        frames = 4 * pcfg.frame_chunk_size - 3  # a training clip: 4f − 3 frames for f latent frames
        return BackendInfo(
            token_dim=pcfg.num_attention_heads * pcfg.attention_head_dim,
            chunk_length=(pcfg.frame_chunk_size - 1) * pcfg.action_per_frame,
            action_period_s=self.config.action_period_s,
            lora_targets=LORA_TARGET_MODULES,
            cameras=tuple(key[len(IMAGE_PREFIX) :] for key in pcfg.obs_cam_keys),
            training_clip_offsets_s=tuple(k * self.config.action_period_s for k in range(frames)),
        )

    @property
    def num_tokens(self) -> int:
        """S = predicted latent frames × latent patches per frame."""
        pcfg = self.policy.config
        h, w = self.policy._latent_hw
        p = pcfg.patch_size
        return pcfg.frame_chunk_size * (h // p[1]) * (w // p[2]) // p[0]

    # --- inputs ----------------------------------------------------------------------------------
    def _clip_error(self, key: str, img: torch.Tensor) -> str | None:
        f = self.policy.config.frame_chunk_size
        if img.ndim == 5 and 1 + (img.shape[1] - 1) // 4 == f:
            return None
        return self._clip_message(key, img)

    def _clip_message(self, key: str, img: torch.Tensor) -> str:
        f = self.policy.config.frame_chunk_size
        return (
            f"lingbot_va backend: training needs {key!r} as a (B, T, 3, H, W) clip of the current and future "
            f"frames with T in [{4 * f - 3}, {4 * f}] (lerobot delta_timestamps = observation_delta_indices; "
            f"the Wan VAE maps T frames to 1 + (T−1)//4 = {f} latent frames), got {tuple(img.shape)}"
        )

    # --- running it ------------------------------------------------------------------------------
    @contextmanager
    def _capture(self) -> Iterator[dict[str, torch.Tensor]]:
        transformer = self.policy.transformer
        mode: dict[str, Any] = {}
        found: dict[str, torch.Tensor] = {}

        def on_call(_m: nn.Module, _args: Any, kwargs: dict[str, Any]) -> None:
            mode["key"] = (bool(kwargs.get("action_mode", False)), int(kwargs.get("update_cache", 0)))

        def on_last_block(_m: nn.Module, _args: Any, out: torch.Tensor) -> None:
            if mode.get("key") == (False, 1):
                found["tokens"] = out[:1]  # conditional half of the CFG batch
            elif mode.get("key") == (True, 1):
                found["latent"] = out[:1]

        with (  # torch's hook handles remove their hooks on exit
            transformer.register_forward_pre_hook(on_call, with_kwargs=True),
            transformer.blocks[-1].register_forward_hook(on_last_block),
        ):
            yield found

    def infer(self, batch: Batch) -> RFMOutput:
        """Per sample one stateless first chunk → chunk ``(B, H_a, 8)``, tokens ``(B, S, D)`` (predicted
        future frames), mask ``(B, S)`` all True, latent ``(B, H_a, D)``. A clip ``(B, T, 3, H, W)`` gives
        its frame 0."""
        state = batch_io.tcp_state(batch, backend=self.name)
        b = state.shape[0]
        texts = batch_io.instructions(batch, b, backend=self.name)
        images = self._images(batch, b, clips=False)
        policy = self.policy
        apf = policy.config.action_per_frame
        actions, tokens, latents = [], [], []
        try:
            for i in range(b):
                sample: dict[str, Any] = {key: img[i : i + 1] for key, img in images.items()}
                sample["task"] = [texts[i]]
                policy.reset()
                with self._capture() as found, self.inference(), seeded(self.config.noise_seed, self.device):
                    model_action = policy.predict_action_chunk(sample)
                actions.append(model_action.clone())
                tokens.append(found["tokens"].float().clone())
                latents.append(found["latent"][:, apf:].float().clone())
        finally:
            policy.reset()  # no streaming state survives a call
        model_action = torch.cat(actions)
        decoded = self.codec.decode_action(state.to(model_action.device), model_action)
        return self.output(decoded, torch.cat(tokens), action_latent=torch.cat(latents))

    def training_loss(self, batch: Batch) -> torch.Tensor:
        """lerobot's dual-stream flow-matching loss (video latents + actions), on CPU through
        :mod:`~fp2_adapters.lerobot_wm.flex_cpu`.

        Needs image clips ``(B, T, 3, H, W)`` (see :meth:`_clip_message`) and ``action (B, H_a, 8)``. The
        action stream has ``frame_chunk_size`` frames: the conditioning frame's actions are zero and masked
        out (as at inference), the chunk fills the others; padded steps (``action_is_pad``) and unused
        channels are masked.
        """
        from fp2_adapters.lerobot_wm.flex_cpu import flex_training_attention

        policy = self.policy
        pcfg = policy.config
        if pcfg.max_sequence_length != TEXT_TOKENS_FOR_TRAINING:
            raise ConfigError(
                f"LingBot-VA training: max_sequence_length={pcfg.max_sequence_length}, but lerobot's "
                "training "
                f"masks assume {TEXT_TOKENS_FOR_TRAINING} text tokens"
            )
        state = batch_io.tcp_state(batch, backend=self.name)
        b, h = state.shape[0], self.chunk_length
        texts = batch_io.instructions(batch, b, backend=self.name)
        clips = self._images(batch, b, clips=True)
        action, valid = batch_io.action_chunk(batch, b, h, backend=self.name)
        fc, apf = pcfg.frame_chunk_size, pcfg.action_per_frame
        policy.reset()  # the KV cache must be empty for the training forward
        policy._ensure_frozen_modules()
        text_emb = policy._get_t5_prompt_embeds(texts, pcfg.max_sequence_length)
        latents = policy._encode_training_latents(clips)

        encoded = self.codec.encode_action(state.cpu(), action.cpu()) * valid[..., None]  # (B, H_a, 7)
        channels = torch.as_tensor(pcfg.used_action_channel_ids[:MODEL_ACTION_DIM])
        stream = torch.zeros(b, pcfg.action_dim, fc, apf)
        stream[:, channels, 1:] = encoded.reshape(b, fc - 1, apf, MODEL_ACTION_DIM).permute(0, 3, 1, 2)
        mask = torch.zeros(b, pcfg.action_dim, fc, apf)
        mask[:, channels, 1:] = valid.reshape(b, 1, fc - 1, apf).float()
        dtype, device = policy.dtype, self.device
        with flex_training_attention(policy):
            loss, _ = policy.training_loss_from_streams(
                latents.to(device),
                stream[..., None].to(device, dtype),
                mask[..., None].to(device, dtype),
                text_emb.to(device),
            )
        return loss

    def make_fake_batch(
        self, batch_size: int = 1, *, with_actions: bool = False, seed: int = 0
    ) -> dict[str, Any]:
        """Random batch; ``with_actions`` gives training clips ``(B, 4·frame_chunk_size, 3, H, W)``."""
        pcfg = self.policy.config
        frames = 4 * pcfg.frame_chunk_size if with_actions else None
        return fake_tcp_batch(
            self, pcfg.height, batch_size, with_actions=with_actions, seed=seed, frames=frames
        )

    # --- persistence -----------------------------------------------------------------------------
    @classmethod
    def _load_policy(cls, config: Any, policy_config: Any, directory: Path, bundled: bool) -> nn.Module:
        """Frozen modules bundled, else from the local directory ``wan_pretrained_path`` names."""
        from transformers.initialization import no_init_weights

        from fp2_adapters.groot.build import load_lerobot_weights
        from fp2_adapters.lerobot_wm.wan_frozen import has_parts, lingbot_frozen, load_parts, torch_dtype

        with no_init_weights(), quiet_hf():
            policy = _policy_class()(policy_config)
        load_lerobot_weights(policy, directory)
        frozen_dir = directory if bundled else Path(policy_config.wan_pretrained_path)
        if not bundled and not has_parts(frozen_dir):
            raise CheckpointError(
                f"LingBot-VA checkpoint {directory}: no bundled vae/, text_encoder/, tokenizer/, and "
                f"wan_pretrained_path={policy_config.wan_pretrained_path!r} is not a local directory with "
                "them (the hub is never used)"
            )
        policy._frozen = lingbot_frozen(
            load_parts(frozen_dir, torch_dtype(policy_config.dtype)), policy_config
        )
        return policy.eval()


__all__ = ["CHECKPOINT_TYPE", "LORA_TARGET_MODULES", "LingbotBackend"]

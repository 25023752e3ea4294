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

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from torch import nn

from fp2.backend import BackendInfo, Batch, RFMOutput
from fp2.checkpoint import CheckpointError
from fp2.config import ConfigError, config_from_dict
from fp2_adapters.groot import batch as batch_io
from fp2_adapters.groot.backend import seeded
from fp2_adapters.groot.quiet import quiet_hf
from fp2_adapters.groot.tcp_codec import MODEL_ACTION_DIM, TcpDeltaCodec, fake_tcp_batch
from fp2_adapters.lerobot_policy import LerobotPolicyBackend
from fp2_adapters.lerobot_wm.lingbot_config import (
    TEXT_TOKENS_FOR_TRAINING,
    LingbotBackendConfig,
    tiny_policy_kwargs,
)

CHECKPOINT_TYPE = "fp2.lingbot_va"
LORA_TARGET_MODULES = ("to_q", "to_k", "to_v")
_IMAGE_PREFIX = "observation.images."


def _policy_class() -> Any:
    from lerobot.policies.lingbot_va.modeling_lingbot_va import LingBotVAPolicy

    return LingBotVAPolicy


class LingbotBackend(LerobotPolicyBackend):
    """LingBot-VA (lerobot) as an FP2 backend. Build it with :meth:`create`; ``module`` is the
    ``LingBotVAPolicy`` (or its peft wrapper)."""

    name = "lingbot_va"
    checkpoint_type = CHECKPOINT_TYPE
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
        self.config = config
        self.checkpoint_path = checkpoint_path
        self.owns_frozen = owns_frozen
        """True when the frozen VAE/text encoder were built or loaded from a checkpoint (saved with it)."""
        self._module: nn.Module = policy
        self._commit_passes = 0
        self._transformer_calls = 0
        self._hooked: int | None = None
        self._hook_transformer()
        pcfg = self.policy.config
        for key in pcfg.obs_cam_keys:
            if not key.startswith(_IMAGE_PREFIX):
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
        self.codec = TcpDeltaCodec(self.chunk_length)

    # --- construction ----------------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        checkpoint: str | os.PathLike[str] | None = None,
        tiny: bool = False,
        seed: int = 0,
        cameras: tuple[str, ...] = ("global", "wrist"),
        **config_overrides: Any,
    ) -> LingbotBackend:
        """Load ``checkpoint`` (a directory written by :meth:`save`), else build a tiny random LingBot-VA
        offline (``tiny=True``; transformer, VAE and text encoder drawn from ``seed``). ``config_overrides``
        set :class:`LingbotBackendConfig` fields."""
        if checkpoint is not None:
            if tiny:
                raise ConfigError(
                    f"LingbotBackend.create: checkpoint {checkpoint} fixes the model; drop tiny=True"
                )
            return cls.load(checkpoint, **config_overrides)
        if not tiny:
            raise ConfigError(
                "LingbotBackend.create: give a local checkpoint directory (saved by this backend) or "
                "tiny=True; "
                "full-size weights cannot be built offline"
            )
        from lerobot.configs import FeatureType, PolicyFeature
        from lerobot.policies.lingbot_va.configuration_lingbot_va import LingBotVAConfig

        from fp2_adapters.lerobot_wm.wan_frozen import build_tiny_parts, lingbot_frozen, torch_dtype

        config = config_from_dict(LingbotBackendConfig, config_overrides, where="lingbot_va config")
        kwargs = tiny_policy_kwargs(tuple(cameras))
        size = (3, kwargs["height"], kwargs["width"])
        pcfg = LingBotVAConfig(
            **kwargs,
            device="cpu",
            input_features={
                key: PolicyFeature(type=FeatureType.VISUAL, shape=size) for key in kwargs["obs_cam_keys"]
            },
        )
        policy_cls = _policy_class()  # imports diffusers, so quiet_hf() below can quiet it
        with torch.random.fork_rng(devices=[]), quiet_hf():
            torch.manual_seed(seed)
            policy = policy_cls(pcfg)
            policy._frozen = lingbot_frozen(build_tiny_parts(torch_dtype(pcfg.dtype), pcfg.text_dim), pcfg)
        return cls(config, policy.eval(), owns_frozen=True)

    # --- what the model is -----------------------------------------------------------------------
    def _module_changed(self) -> None:
        self._hook_transformer()

    def _hook_transformer(self) -> None:
        transformer = self.policy.transformer
        if self._hooked == id(transformer):
            return

        def count(_m: nn.Module, _args: Any, kwargs: dict[str, Any]) -> None:
            self._transformer_calls += 1
            if not kwargs.get("action_mode", False) and kwargs.get("update_cache", 0) == 1:
                self._commit_passes += 1

        transformer.register_forward_pre_hook(count, with_kwargs=True)
        self._hooked = id(transformer)

    @property
    def num_forward_calls(self) -> int:  # type: ignore[override]
        """Video passes that commit the predicted frames (and give the tokens): one per sample per infer."""
        return self._commit_passes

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
            cameras=tuple(key[len(_IMAGE_PREFIX) :] for key in pcfg.obs_cam_keys),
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
    def _images(self, batch: Batch, b: int, *, clips: bool) -> dict[str, torch.Tensor]:
        """``obs_cam_keys`` → float images in [0, 1]: ``(B, 3, H, W)`` (frame 0 of a clip), or the clips."""
        out = {}
        for cam, key in zip(self.camera_names, self.policy.config.obs_cam_keys, strict=True):
            img = batch_io.camera_image(batch, cam, b, backend=self.name, allow_clip=True)
            img = img.float() / 255.0 if img.dtype == torch.uint8 else img.float()
            if clips:
                if img.ndim != 5:
                    raise batch_io.BatchError(self._clip_message(key, img))
            elif img.ndim == 5:
                img = img[:, 0]
            out[key] = img.to(self.device)
        return out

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

        handles = [
            transformer.register_forward_pre_hook(on_call, with_kwargs=True),
            transformer.blocks[-1].register_forward_hook(on_last_block),
        ]
        try:
            yield found
        finally:
            for handle in handles:
                handle.remove()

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
        was_training = self._module.training
        try:
            for i in range(b):
                sample: dict[str, Any] = {key: img[i : i + 1] for key, img in images.items()}
                sample["task"] = [texts[i]]
                policy.reset()
                with (
                    self._capture() as found,
                    torch.inference_mode(),
                    seeded(self.config.noise_seed, self.device),
                ):
                    model_action = policy.predict_action_chunk(sample)
                actions.append(model_action.clone())
                tokens.append(found["tokens"].float().clone())
                latents.append(found["latent"][:, apf:].float().clone())
        finally:
            policy.reset()  # no streaming state survives a call
            self._module.train(was_training)
        model_action = torch.cat(actions)
        decoded = self.codec.decode_action(state.to(model_action.device), model_action)
        tok = torch.cat(tokens)
        return RFMOutput(
            actions=decoded,
            action_period_s=self.action_period_s,
            tokens=tok,
            token_mask=torch.ones(tok.shape[:2], dtype=torch.bool, device=tok.device),
            _action_latent=torch.cat(latents),
            backend=self.name,
        )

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
        for key, clip in clips.items():
            if 1 + (clip.shape[1] - 1) // 4 != fc:
                raise batch_io.BatchError(self._clip_message(key, clip))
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
            self.camera_names,
            pcfg.height,
            batch_size,
            self.chunk_length,
            with_actions=with_actions,
            seed=seed,
            frames=frames,
        )

    # --- persistence -----------------------------------------------------------------------------
    def _bundles_frozen(self) -> bool:
        return self.owns_frozen or self.config.bundle_frozen

    def _fp2_meta(self) -> dict[str, Any]:
        return {"frozen": "bundled" if self._bundles_frozen() else self.policy.config.wan_pretrained_path}

    def _save_extras(self, directory: Path) -> None:
        from fp2_adapters.lerobot_wm.wan_frozen import lingbot_parts, save_parts

        if self._bundles_frozen():
            self.policy._ensure_frozen_modules()
            save_parts(lingbot_parts(self.policy._frozen), directory)

    @classmethod
    def load(cls, directory: str | os.PathLike[str], **config_overrides: Any) -> LingbotBackend:
        """Rebuild from :meth:`save`'s directory offline; frozen modules from the checkpoint if bundled, else
        from the local directory ``wan_pretrained_path`` names."""
        from transformers.initialization import no_init_weights

        from fp2_adapters.groot.build import load_lerobot_weights, read_lerobot_config
        from fp2_adapters.lerobot_wm.wan_frozen import has_parts, lingbot_frozen, load_parts, torch_dtype

        d = Path(directory)
        config, _, stats = cls.read_fp2(d, config_overrides)
        pcfg = read_lerobot_config(d, "lingbot_va")
        if not torch.cuda.is_available():
            pcfg.device = "cpu"
        policy_cls = _policy_class()
        with no_init_weights(), quiet_hf():
            policy = policy_cls(pcfg)
        load_lerobot_weights(policy, d)
        bundled = has_parts(d)
        frozen_dir = d if bundled else Path(pcfg.wan_pretrained_path)
        if not bundled and not has_parts(frozen_dir):
            raise CheckpointError(
                f"LingBot-VA checkpoint {d}: no bundled vae/, text_encoder/, tokenizer/, and "
                "wan_pretrained_path="
                f"{pcfg.wan_pretrained_path!r} is not a local directory with them (the hub is never used)"
            )
        policy._frozen = lingbot_frozen(load_parts(frozen_dir, torch_dtype(pcfg.dtype)), pcfg)
        backend = cls(config, policy.eval(), checkpoint_path=str(d), owns_frozen=bundled)
        backend.set_codec_stats(stats, d)
        backend.eval()
        return backend


__all__ = ["CHECKPOINT_TYPE", "LORA_TARGET_MODULES", "LingbotBackend"]

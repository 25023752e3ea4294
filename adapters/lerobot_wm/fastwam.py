"""FastwamBackend: lerobot 0.6.1's FastWAM world-action model behind FP2's backend contract.

FastWAM mixes a Wan2.2 video DiT and an action DiT layer by layer (MoT). At inference it VAE-encodes the
current frame, runs **one** cached video pass (``mode="video_prefill"``: the first-frame tokens at t = 0,
keeping each layer's K/V) and then ``num_inference_steps`` action-only denoising passes that attend to that
cache — it predicts no future frames at inference (its video loss shapes the features in training).

From the same ``predict_action_chunk`` call, forward hooks on the last MoT layer capture

- tokens ``(B, S, D_video)``: the layer's video output on the prefill pass (S = latent patches of the current
  frame, all valid);
- the action-expert latent ``(B, H_a, D_action)``: its action output on the final denoising pass.

``num_forward_calls`` counts video prefill passes (one per sample per call; lerobot loops over the batch).
Actions use :class:`~fp2_adapters.groot.tcp_codec.TcpDeltaCodec` (7-D pose delta + gripper), the TCP state
(codec-normalised) is FastWAM's proprio token. LoRA targets: ``q``/``k``/``v`` of every self- and
cross-attention of both experts.

lerobot loads FastWAM's frozen VAE / UMT5 / tokenizer from the hub inside the policy constructor; three
scoped patches (``load_pretrained_wan_vae``, ``load_pretrained_wan_text_encoder``, ``build_wan_tokenizer`` in
``modeling_fastwam``) hand it local ones instead (tiny random, bundled in the checkpoint, or ``frozen_path``).
Checkpoint directory: lerobot's layout + ``fp2/`` (type ``fp2.fastwam``) + bundled ``vae/``,
``text_encoder/``, ``tokenizer/`` + ``adapter/``.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from unittest import mock

import torch
from torch import nn

from fp2.backend import BackendInfo, Batch, RFMOutput
from fp2.checkpoint import CheckpointError
from fp2.config import ConfigError, config_from_dict
from fp2_adapters.groot import batch as batch_io
from fp2_adapters.groot.quiet import quiet_hf
from fp2_adapters.groot.tcp_codec import MODEL_ACTION_DIM, TCP_STATE_DIM, TcpDeltaCodec, fake_tcp_batch
from fp2_adapters.lerobot_policy import LerobotPolicyBackend
from fp2_adapters.lerobot_wm.fastwam_config import FastwamBackendConfig, tiny_policy_kwargs
from fp2_adapters.lerobot_wm.wan_frozen import WanFrozenParts

CHECKPOINT_TYPE = "fp2.fastwam"
LORA_TARGET_MODULES = ("q", "k", "v")
_IMAGE_PREFIX = "observation.images."
# FastWAM wraps attention in torch.amp.autocast("cuda", …), which warns on CPU-only machines.
_CPU_AUTOCAST_WARNING = "CUDA is not available or torch_xla is imported"


@contextmanager
def _quiet_autocast() -> Iterator[None]:
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_CPU_AUTOCAST_WARNING)
        yield


@contextmanager
def _local_frozen(parts: WanFrozenParts) -> Iterator[None]:
    """While a ``FastWAMPolicy`` is constructed: its frozen sub-models come from ``parts``, not the hub."""
    from lerobot.policies.fastwam import modeling_fastwam
    from lerobot.policies.fastwam.wan.adapters import WanVideoVAE38
    from lerobot.policies.fastwam.wan.components import WanTextEncoder, WanTokenizer

    class LocalWanTokenizer(WanTokenizer):
        def __init__(self, tokenizer: Any, seq_len: int) -> None:  # no hub lookup
            self.tokenizer = tokenizer
            self.seq_len = int(seq_len)

    def vae(*, torch_dtype: torch.dtype, device: str) -> Any:
        return WanVideoVAE38(dtype=torch_dtype, device=device, pretrained=parts.vae)

    def text_encoder(*, torch_dtype: torch.dtype, device: str, **_: Any) -> Any:
        return WanTextEncoder(dtype=torch_dtype, device=device, pretrained=parts.text_encoder)

    def tokenizer(*, tokenizer_max_len: int, **_: Any) -> Any:
        return LocalWanTokenizer(parts.tokenizer, tokenizer_max_len)

    with (
        mock.patch.object(modeling_fastwam, "load_pretrained_wan_vae", vae),
        mock.patch.object(modeling_fastwam, "load_pretrained_wan_text_encoder", text_encoder),
        mock.patch.object(modeling_fastwam, "build_wan_tokenizer", tokenizer),
    ):
        yield


def _build_policy(pcfg: Any, parts: WanFrozenParts, *, skip_init: bool = False) -> Any:
    from contextlib import nullcontext

    from lerobot.policies.fastwam.modeling_fastwam import FastWAMPolicy
    from transformers.initialization import no_init_weights

    init = no_init_weights() if skip_init else nullcontext()
    with _local_frozen(parts), init, quiet_hf():
        return FastWAMPolicy(pcfg).eval()


class FastwamBackend(LerobotPolicyBackend):
    """FastWAM (lerobot) as an FP2 backend. Build it with :meth:`create`; ``module`` is the ``FastWAMPolicy``
    (or its peft wrapper)."""

    name = "fastwam"
    checkpoint_type = CHECKPOINT_TYPE
    policy_type = "fastwam"
    config_class = FastwamBackendConfig

    def __init__(
        self,
        config: FastwamBackendConfig,
        policy: nn.Module,
        *,
        checkpoint_path: str | None = None,
        owns_frozen: bool = False,
    ) -> None:
        self.config = config
        self.checkpoint_path = checkpoint_path
        self.owns_frozen = owns_frozen
        self._module: nn.Module = policy
        self._prefill_passes = 0
        self._hooked: int | None = None
        self._hook_last_layer()
        pcfg = self.policy.config
        if pcfg.action_dim != MODEL_ACTION_DIM or pcfg.proprio_dim != TCP_STATE_DIM:
            raise ConfigError(
                f"FastWAM action_dim/proprio_dim = {pcfg.action_dim}/{pcfg.proprio_dim}: FP2 feeds the "
                f"{MODEL_ACTION_DIM}-D pose delta + gripper and the {TCP_STATE_DIM}-D TCP state"
            )
        pcfg.inference_seed = config.noise_seed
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
    ) -> FastwamBackend:
        """Load ``checkpoint`` (a directory written by :meth:`save`), else build a tiny random FastWAM offline
        (``tiny=True``; DiTs, VAE and text encoder drawn from ``seed``). ``config_overrides`` set
        :class:`FastwamBackendConfig` fields."""
        if checkpoint is not None:
            if tiny:
                raise ConfigError(
                    f"FastwamBackend.create: checkpoint {checkpoint} fixes the model; drop tiny"
                )
            return cls.load(checkpoint, **config_overrides)
        if not tiny:
            raise ConfigError(
                "FastwamBackend.create: give a local checkpoint directory (saved by this backend) or "
                "tiny=True; full-size weights cannot be built offline"
            )
        from lerobot.configs import FeatureType, PolicyFeature
        from lerobot.policies.fastwam.configuration_fastwam import FastWAMConfig

        from fp2_adapters.lerobot_wm.wan_frozen import build_tiny_parts, torch_dtype

        config = config_from_dict(FastwamBackendConfig, config_overrides, where="fastwam config")
        kwargs = tiny_policy_kwargs(tuple(cameras))
        height, width = kwargs["image_size"]
        features = {
            f"{_IMAGE_PREFIX}{cam}": PolicyFeature(
                type=FeatureType.VISUAL, shape=(3, height, width // len(cameras))
            )
            for cam in cameras
        }
        features["observation.state"] = PolicyFeature(type=FeatureType.STATE, shape=(TCP_STATE_DIM,))
        action = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(MODEL_ACTION_DIM,))}
        pcfg = FastWAMConfig(**kwargs, input_features=features, output_features=action, device="cpu")
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            parts = build_tiny_parts(torch_dtype(pcfg.torch_dtype), int(pcfg.video_dit_config["text_dim"]))
            policy = _build_policy(pcfg, parts)
        return cls(config, policy, owns_frozen=True)

    # --- what the model is -----------------------------------------------------------------------
    def _module_changed(self) -> None:
        self._hook_last_layer()

    def _hook_last_layer(self) -> None:
        layer = self.policy.model.mot.layers[-1]
        if self._hooked == id(layer):
            return

        def count(_m: nn.Module, _args: Any, kwargs: dict[str, Any]) -> None:
            if kwargs.get("mode") == "video_prefill":
                self._prefill_passes += 1

        layer.register_forward_pre_hook(count, with_kwargs=True)
        self._hooked = id(layer)

    @property
    def num_forward_calls(self) -> int:  # type: ignore[override]
        """Video prefill passes (the one video pass per sample whose output is the tokens)."""
        return self._prefill_passes

    @property
    def parts(self) -> WanFrozenParts:
        """The frozen VAE, text encoder and tokenizer the policy holds."""
        model = self.policy.model
        return WanFrozenParts(model.vae.vae, model.text_encoder.model, model.tokenizer.tokenizer)

    @property
    def info(self) -> BackendInfo:
        pcfg = self.policy.config
        period = self.config.action_period_s
        return BackendInfo(
            token_dim=int(pcfg.video_dit_config["hidden_dim"]),
            chunk_length=int(pcfg.action_horizon),
            action_period_s=period,
            lora_targets=LORA_TARGET_MODULES,
            # FastWAM's width-concatenation order (sorted keys, as lerobot stacks them)
            cameras=tuple(key[len(_IMAGE_PREFIX) :] for key in sorted(pcfg.image_features)),
            training_clip_offsets_s=tuple(k * period for k in range(pcfg.model_video_frames)),
        )

    @property
    def num_tokens(self) -> int:
        """S = latent patches of the current frame (all cameras side by side)."""
        pcfg = self.policy.config
        h, w = pcfg.image_size
        p = pcfg.video_dit_config["patch_size"]
        return (h // 16 // p[1]) * (w // 16 // p[2])

    # --- running it ------------------------------------------------------------------------------
    def _sample(self, batch: Batch, *, clips: bool) -> tuple[dict[str, Any], torch.Tensor]:
        state = batch_io.tcp_state(batch, backend=self.name)
        b = state.shape[0]
        sample: dict[str, Any] = {"task": batch_io.instructions(batch, b, backend=self.name)}
        frames = self.policy.config.model_video_frames
        for cam in self.camera_names:
            img = batch_io.camera_image(batch, cam, b, backend=self.name, allow_clip=True)
            img = img.float() / 255.0 if img.dtype == torch.uint8 else img.float()
            if clips and (img.ndim != 5 or img.shape[1] != frames):
                raise batch_io.BatchError(
                    f"fastwam backend: training needs '{_IMAGE_PREFIX}{cam}' as a (B, {frames}, 3, H, W) "
                    "clip "
                    f"(lerobot delta_timestamps = observation_delta_indices), got {tuple(img.shape)}"
                )
            if not clips and img.ndim == 5:
                img = img[:, 0]
            sample[f"{_IMAGE_PREFIX}{cam}"] = img.to(self.device)
        sample["observation.state"] = self.codec.encode_state(state.cpu()).to(self.device)
        return sample, state

    @contextmanager
    def _capture(self) -> Iterator[list[dict[str, torch.Tensor]]]:
        per_sample: list[dict[str, torch.Tensor]] = []

        def on_layer(_m: nn.Module, _args: Any, kwargs: dict[str, Any], out: Any) -> None:
            if kwargs.get("mode") == "video_prefill":
                per_sample.append({"tokens": out[0]})
            elif kwargs.get("mode") == "action_cached" and per_sample:
                per_sample[-1]["latent"] = out  # the last denoising step stays

        handle = self.policy.model.mot.layers[-1].register_forward_hook(on_layer, with_kwargs=True)
        try:
            yield per_sample
        finally:
            handle.remove()

    def infer(self, batch: Batch) -> RFMOutput:
        """One video prefill per sample → chunk ``(B, H_a, 8)``, tokens ``(B, S, D)`` (current-frame video
        tokens), mask ``(B, S)`` all True, latent ``(B, H_a, D_action)``. A clip gives its frame 0."""
        sample, state = self._sample(batch, clips=False)
        was_training = self._module.training
        try:
            with self._capture() as found, torch.inference_mode(), _quiet_autocast():
                model_action = self.policy.predict_action_chunk(sample)
        finally:
            self._module.train(was_training)
        tokens = torch.cat([f["tokens"] for f in found]).float().clone()
        latent = torch.cat([f["latent"] for f in found]).float().clone()
        actions = self.codec.decode_action(state.to(model_action.device), model_action.clone())
        return RFMOutput(
            actions=actions,
            action_period_s=self.action_period_s,
            tokens=tokens,
            token_mask=torch.ones(tokens.shape[:2], dtype=torch.bool, device=tokens.device),
            _action_latent=latent,
            backend=self.name,
        )

    def training_loss(self, batch: Batch) -> torch.Tensor:
        """FastWAM's joint loss: ``lambda_video`` × video flow matching on the clip + ``lambda_action`` ×
        action flow matching on the codec's normalised chunk (``action_is_pad`` steps excluded)."""
        sample, state = self._sample(batch, clips=True)
        b = state.shape[0]
        action, valid = batch_io.action_chunk(batch, b, self.chunk_length, backend=self.name)
        encoded = self.codec.encode_action(state.cpu(), action.cpu()) * valid[..., None]
        sample["action"] = encoded.to(self.device)
        sample["action_is_pad"] = (~valid).to(self.device)
        with _quiet_autocast():
            loss, _ = self.policy.forward(sample)
        return loss

    def make_fake_batch(
        self, batch_size: int = 1, *, with_actions: bool = False, seed: int = 0
    ) -> dict[str, Any]:
        """Random batch; ``with_actions`` gives training clips ``(B, model_video_frames, 3, H, W)``."""
        pcfg = self.policy.config
        frames = pcfg.model_video_frames if with_actions else None
        return fake_tcp_batch(
            self.camera_names,
            int(pcfg.image_size[0]),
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
        return {"frozen": "bundled" if self._bundles_frozen() else self.config.frozen_path}

    def _save_extras(self, directory: Path) -> None:
        from fp2_adapters.lerobot_wm.wan_frozen import save_parts

        if self._bundles_frozen():
            save_parts(self.parts, directory)

    @classmethod
    def load(cls, directory: str | os.PathLike[str], **config_overrides: Any) -> FastwamBackend:
        """Rebuild from :meth:`save`'s directory offline; frozen modules from the checkpoint if bundled, else
        from ``frozen_path``, else from lerobot's ``model_id`` when it is a local directory."""
        from fp2_adapters.groot.build import load_lerobot_weights, read_lerobot_config
        from fp2_adapters.lerobot_wm.wan_frozen import has_parts, load_parts, torch_dtype

        d = Path(directory)
        config, _, stats = cls.read_fp2(d, config_overrides)
        pcfg = read_lerobot_config(d, "fastwam")
        if not torch.cuda.is_available():
            pcfg.device = "cpu"
        bundled = has_parts(d)
        # A checkpoint lerobot saved names its Wan2.2 directory in model_id (a hub id or a local path).
        frozen_dir = d if bundled else (config.frozen_path or pcfg.model_id)
        if not has_parts(frozen_dir):
            raise CheckpointError(
                f"FastWAM checkpoint {d}: no bundled vae/, text_encoder/, tokenizer/, and neither "
                f"frozen_path={config.frozen_path!r} nor lerobot's model_id={pcfg.model_id!r} is a local "
                "directory with them (the hub is never used)"
            )
        parts = load_parts(frozen_dir, torch_dtype(pcfg.torch_dtype))
        policy = _build_policy(pcfg, parts, skip_init=True)
        load_lerobot_weights(policy, d)
        backend = cls(config, policy, checkpoint_path=str(d), owns_frozen=bundled)
        backend.set_codec_stats(stats, d)
        backend.eval()
        return backend


__all__ = ["CHECKPOINT_TYPE", "LORA_TARGET_MODULES", "FastwamBackend"]

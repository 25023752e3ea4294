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

import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from unittest import mock

import torch
from torch import nn

from fp2 import batch as batch_io
from fp2.backend import BackendInfo, Batch, RFMOutput
from fp2.checkpoint import CheckpointError
from fp2.config import ConfigError
from fp2_adapters.groot.quiet import quiet_hf
from fp2_adapters.groot.tcp_codec import MODEL_ACTION_DIM, TCP_STATE_DIM
from fp2_adapters.lerobot_wm.fastwam_config import FastwamBackendConfig, tiny_policy_kwargs
from fp2_adapters.lerobot_wm.wan_backend import IMAGE_PREFIX, WanPolicyBackend
from fp2_adapters.lerobot_wm.wan_frozen import WanFrozenParts
from fp2_adapters.toy.fake_batch import fake_tcp_batch

CHECKPOINT_TYPE = "fp2.fastwam"
LORA_TARGET_MODULES = ("q", "k", "v")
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


class FastwamBackend(WanPolicyBackend):
    """FastWAM (lerobot) as an FP2 backend. Build it with :meth:`create`; ``module`` is the ``FastWAMPolicy``
    (or its peft wrapper). ``num_forward_calls`` counts video prefill passes."""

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
        super().__init__(config, policy, checkpoint_path=checkpoint_path, owns_frozen=owns_frozen)
        pcfg = self.policy.config
        if pcfg.action_dim != MODEL_ACTION_DIM or pcfg.proprio_dim != TCP_STATE_DIM:
            raise ConfigError(
                f"FastWAM action_dim/proprio_dim = {pcfg.action_dim}/{pcfg.proprio_dim}: FP2 feeds the "
                f"{MODEL_ACTION_DIM}-D pose delta + gripper and the {TCP_STATE_DIM}-D TCP state"
            )
        pcfg.inference_seed = config.noise_seed

    # --- construction ----------------------------------------------------------------------------
    @classmethod
    def _tiny_policy(cls, cameras: tuple[str, ...]) -> nn.Module:
        from lerobot.configs import FeatureType, PolicyFeature
        from lerobot.policies.fastwam.configuration_fastwam import FastWAMConfig

        from fp2_adapters.lerobot_wm.wan_frozen import build_tiny_parts, torch_dtype

        kwargs = tiny_policy_kwargs(cameras)
        height, width = kwargs["image_size"]
        features = {
            f"{IMAGE_PREFIX}{cam}": PolicyFeature(
                type=FeatureType.VISUAL, shape=(3, height, width // len(cameras))
            )
            for cam in cameras
        }
        features["observation.state"] = PolicyFeature(type=FeatureType.STATE, shape=(TCP_STATE_DIM,))
        action = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(MODEL_ACTION_DIM,))}
        pcfg = FastWAMConfig(**kwargs, input_features=features, output_features=action, device="cpu")
        parts = build_tiny_parts(torch_dtype(pcfg.torch_dtype), int(pcfg.video_dit_config["text_dim"]))
        return _build_policy(pcfg, parts)

    # --- what the model is -----------------------------------------------------------------------
    def _counted_module(self) -> nn.Module:
        return self.policy.model.mot.layers[-1]

    def _count(self, kwargs: dict[str, Any]) -> None:
        if kwargs.get("mode") == "video_prefill":  # the one video pass per sample whose output is the tokens
            self._forward_passes += 1

    @property
    def parts(self) -> WanFrozenParts:
        model = self.policy.model
        return WanFrozenParts(model.vae.vae, model.text_encoder.model, model.tokenizer.tokenizer)

    def _frozen_source(self) -> str | None:
        return self.config.frozen_path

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
            cameras=tuple(key[len(IMAGE_PREFIX) :] for key in sorted(pcfg.image_features)),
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
    def _clip_error(self, key: str, img: torch.Tensor) -> str | None:
        frames = self.policy.config.model_video_frames
        if img.ndim == 5 and img.shape[1] == frames:
            return None
        return (
            f"fastwam backend: training needs '{key}' as a (B, {frames}, 3, H, W) clip "
            f"(lerobot delta_timestamps = observation_delta_indices), got {tuple(img.shape)}"
        )

    def _sample(self, batch: Batch, *, clips: bool) -> tuple[dict[str, Any], torch.Tensor]:
        state = batch_io.tcp_state(batch, backend=self.name)
        b = state.shape[0]
        sample: dict[str, Any] = {"task": batch_io.instructions(batch, b, backend=self.name)}
        sample.update(self._images(batch, b, clips=clips))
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

        with self.policy.model.mot.layers[-1].register_forward_hook(on_layer, with_kwargs=True):
            yield per_sample

    def infer(self, batch: Batch) -> RFMOutput:
        """One video prefill per sample → chunk ``(B, H_a, 8)``, tokens ``(B, S, D)`` (current-frame video
        tokens), mask ``(B, S)`` all True, latent ``(B, H_a, D_action)``. A clip gives its frame 0."""
        sample, state = self._sample(batch, clips=False)
        with self._capture() as found, self.inference(), _quiet_autocast():
            model_action = self.policy.predict_action_chunk(sample)
        tokens = torch.cat([f["tokens"] for f in found]).float().clone()
        latent = torch.cat([f["latent"] for f in found]).float().clone()
        actions = self.codec.decode_action(state.to(model_action.device), model_action.clone())
        return self.output(actions, tokens, action_latent=latent)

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
            self,
            int(pcfg.image_size[0]),
            batch_size,
            with_actions=with_actions,
            seed=seed,
            frames=frames,
        )

    # --- persistence -----------------------------------------------------------------------------
    @classmethod
    def _load_policy(cls, config: Any, policy_config: Any, directory: Path, bundled: bool) -> nn.Module:
        """Frozen modules bundled, else from ``frozen_path``, else from lerobot's ``model_id`` when it is a
        local directory (a checkpoint lerobot saved names its Wan2.2 directory there: a hub id or a path)."""
        from fp2_adapters.groot.build import load_lerobot_weights
        from fp2_adapters.lerobot_wm.wan_frozen import has_parts, load_parts, torch_dtype

        frozen_dir = directory if bundled else (config.frozen_path or policy_config.model_id)
        if not has_parts(frozen_dir):
            raise CheckpointError(
                f"FastWAM checkpoint {directory}: no bundled vae/, text_encoder/, tokenizer/, and neither "
                f"frozen_path={config.frozen_path!r} nor lerobot's model_id={policy_config.model_id!r} is a "
                "local directory with them (the hub is never used)"
            )
        parts = load_parts(frozen_dir, torch_dtype(policy_config.torch_dtype))
        policy = _build_policy(policy_config, parts, skip_init=True)
        load_lerobot_weights(policy, directory)
        return policy


__all__ = ["CHECKPOINT_TYPE", "LORA_TARGET_MODULES", "FastwamBackend"]

"""π0 and π0.5 behind FP2's backend contract: lerobot 0.6.1's real ``PI0Policy`` / ``PI05Policy``.

One :meth:`PiBackend.infer` is one call of lerobot's ``predict_action_chunk`` (one VLM prefix pass +
the flow-matching denoising loop); the contextual tokens are the prefix hidden states of that very call
(:mod:`fp2_adapters.pi.capture`). Inputs go through lerobot's own pre/post-processors with a local
tokenizer (:mod:`fp2_adapters.pi.processing`); the action space is FP2's 8-D TCP pose layout
(:mod:`fp2_adapters.pi.action_space`). Nothing here touches the hub.

lerobot is imported lazily (~12 s, ~1.2 GB): importing this module does not import it.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import torch
from torch import nn

import fp2
from fp2 import lora
from fp2.backend import BackendInfo, Batch, RFMBackend, RFMOutput
from fp2.checkpoint import CheckpointError
from fp2.config import ConfigError, config_from_dict, config_to_dict
from fp2_adapters.pi import lerobot_checkpoint as ckpt
from fp2_adapters.pi import processing
from fp2_adapters.pi.action_space import (
    ACTION_KEY,
    POSE_DIM,
    STATE_KEY,
    check_pose,
    to_tcp_chunk,
)
from fp2_adapters.pi.capture import PrefixCapture
from fp2_adapters.pi.config import PiBackendConfig, TinyPiArchitecture, tiny_policy_overrides
from fp2_adapters.pi.inputs import BatchError, action_targets, fake_batch, lerobot_frame
from fp2_adapters.pi.tiny import build_tiny_tokenizer

_FP2_FIELDS = frozenset(f.name for f in dataclasses.fields(PiBackendConfig)) - {"variant", "tiny"}
_LM_STACKS = ("language_model", "gemma_expert.model")
_VARIANT_PROJECTIONS = {
    "pi0": ("state_proj", "action_time_mlp_in", "action_time_mlp_out"),
    "pi05": ("time_mlp_in", "time_mlp_out"),
}


def _split_overrides(overrides: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split into ``PiBackendConfig`` fields and lerobot config fields (``image_size=N`` is
    ``image_resolution=(N, N)``)."""
    fp2_side = {k: v for k, v in overrides.items() if k in _FP2_FIELDS}
    policy_side = {k: v for k, v in overrides.items() if k not in _FP2_FIELDS}
    if "image_size" in policy_side:
        size = int(policy_side.pop("image_size"))
        policy_side["image_resolution"] = (size, size)
    if "cameras" in fp2_side:
        fp2_side["cameras"] = tuple(fp2_side["cameras"])
    return fp2_side, policy_side


class PiBackend(RFMBackend):
    """A lerobot π policy as an FP2 backend. Use :class:`Pi0Backend` / :class:`Pi05Backend`.

    ``module`` is the lerobot policy (or its peft wrapper); ``policy`` is always the policy itself.
    """

    name = "pi"
    variant: ClassVar[str] = ""

    def __init__(
        self,
        config: PiBackendConfig,
        policy: nn.Module,
        tokenizer: Any,
        preprocessor: Any,
        postprocessor: Any,
        *,
        checkpoint_path: str | None = None,
    ) -> None:
        if config.variant != self.variant:
            raise ConfigError(
                f"{type(self).__name__}: config.variant is {config.variant!r}, not {self.variant!r}"
            )
        self.config = config
        self.tokenizer = tokenizer
        self.preprocessor = preprocessor
        """lerobot's input pipeline (normalise, prompt, tokenise); see :mod:`fp2_adapters.pi.processing`."""
        self.postprocessor = postprocessor
        self.checkpoint_path = checkpoint_path
        self._module: nn.Module = policy
        self._capture = PrefixCapture(policy.model)
        embedding_rows = self.policy.model.paligemma_with_expert.paligemma.config.text_config.vocab_size
        if len(tokenizer) > embedding_rows:
            raise ConfigError(
                f"{self.name} backend: tokenizer has {len(tokenizer)} tokens but the model embeds only "
                f"{embedding_rows}; use the tokenizer the checkpoint was trained with"
            )

    # --- construction ------------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        checkpoint: str | os.PathLike[str] | None = None,
        tiny: bool = False,
        *,
        adapter: str | os.PathLike[str] | None = None,
        tokenizer_dir: str | os.PathLike[str] | None = None,
        seed: int = 0,
        **overrides: Any,
    ) -> PiBackend:
        """Load ``checkpoint`` (a local lerobot policy directory, see :meth:`load`), else build a random
        model — tiny (offline, with a locally built tokenizer) if ``tiny`` — with weights drawn from ``seed``.

        ``overrides`` are :class:`PiBackendConfig` fields (``cameras``, ``action_period_s``, ``device``,
        ``noise_seed``) or lerobot config fields (``chunk_size``, ``n_action_steps``,
        ``num_inference_steps``, ``image_size``/``image_resolution``, ``tokenizer_max_length``, ``dtype``…).
        """
        if checkpoint is not None:
            if tiny:
                raise ConfigError(
                    f"{cls.variant} backend: checkpoint {checkpoint} fixes the model; drop tiny"
                )
            return cls.load(checkpoint, adapter=adapter, tokenizer_dir=tokenizer_dir, **overrides)
        if not cls.variant:
            raise ConfigError("PiBackend.create: build a model with Pi0Backend or Pi05Backend")
        if adapter is not None:
            raise ConfigError(f"{cls.variant} backend: adapter {adapter} needs its base checkpoint=DIR")
        with ckpt.hub_offline():
            return cls._build_random(tiny, tokenizer_dir, seed, overrides)

    @classmethod
    def _build_random(
        cls, tiny: bool, tokenizer_dir: str | os.PathLike[str] | None, seed: int, overrides: dict[str, Any]
    ) -> PiBackend:
        fp2_side, policy_side = _split_overrides(overrides)
        config = PiBackendConfig(variant=cls.variant, tiny=TinyPiArchitecture() if tiny else None, **fp2_side)
        if tokenizer_dir is not None:
            tokenizer = processing.load_tokenizer(processing.find_tokenizer_dir(None, tokenizer_dir))
        elif tiny:
            tokenizer = build_tiny_tokenizer()
        else:
            processing.find_tokenizer_dir(None, None)  # raises: a real-size model needs the real tokenizer
        base = tiny_policy_overrides(cls.variant) if tiny else {}
        policy_config = ckpt.make_policy_config(config, None, {**base, **policy_side})
        # Built on its target device: a full-size random init on a GPU takes seconds, on a CPU minutes.
        with torch.random.fork_rng(devices=[]), torch.device(policy_config.device):
            torch.manual_seed(seed)
            policy = ckpt.build_policy(cls.variant, policy_config, config.tiny)
        pre, post = processing.build_processors(cls.variant, policy.config, tokenizer)
        return cls(config, policy, tokenizer, pre, post).eval()

    # --- what the model is -------------------------------------------------------------------
    def _module_changed(self) -> None:
        if self._capture.model is not self.policy.model:
            self._capture.close()
            self._capture = PrefixCapture(self.policy.model)

    @property
    def policy(self) -> Any:
        """The lerobot ``PI0Policy`` / ``PI05Policy`` (inside the peft wrapper when LoRA-adapted)."""
        return self.model

    @property
    def info(self) -> BackendInfo:
        return BackendInfo(
            token_dim=int(self.policy.model.paligemma_with_expert.paligemma.config.text_config.hidden_size),
            # H_a = lerobot's n_action_steps (the executed part of the chunk_size prediction)
            chunk_length=int(self.policy.config.n_action_steps),
            action_period_s=self.config.action_period_s,
            lora_targets=self._lora_targets(),
            cameras=tuple(self.config.cameras),
        )

    @property
    def action_latent_dim(self) -> int:
        return int(self.policy.model.paligemma_with_expert.gemma_expert.config.hidden_size)

    @property
    def num_tokens(self) -> int:
        """S: SigLIP patches per camera slot (incl. lerobot's ``empty_cameras``) + the tokenizer length."""
        vision = self.policy.model.paligemma_with_expert.paligemma.config.vision_config
        patches = (vision.image_size // vision.patch_size) ** 2
        return len(self.policy.config.image_features) * patches + self.policy.config.tokenizer_max_length

    def _lora_targets(self) -> tuple[str, ...]:
        """Every attention and MLP linear of both Gemmas (PaliGemma LM + action expert), not SigLIP, and
        the flow-matching projections (what lerobot's own peft defaults adapt).

        SigLIP's attention also names its linears ``q_proj/k_proj/v_proj``, so those are given by path
        (peft matches target names as module-name suffixes); ``o_proj`` and the MLP names are Gemma-only.
        """
        depth = len(self.policy.model.paligemma_with_expert.paligemma.model.language_model.layers)
        qkv = tuple(
            f"{stack}.layers.{i}.self_attn.{proj}"
            for stack in _LM_STACKS
            for i in range(depth)
            for proj in ("q_proj", "k_proj", "v_proj")
        )
        shared = ("o_proj", "gate_proj", "up_proj", "down_proj", "action_in_proj", "action_out_proj")
        return qkv + shared + _VARIANT_PROJECTIONS[self.variant]

    @property
    def num_forward_calls(self) -> int:  # type: ignore[override]
        """VLM (backbone) passes so far: one per :meth:`infer`, one per :meth:`training_loss`."""
        return self._capture.num_vlm_passes

    # --- normalisation -----------------------------------------------------------------------
    def normalization_stats(self) -> dict[str, dict[str, torch.Tensor]]:
        """The pre-processor's statistics, ``{feature: {stat: tensor}}`` (empty = identity)."""
        return processing.normalizer_stats(self.preprocessor)

    def set_normalization(self, stats: Mapping[str, Mapping[str, Any]]) -> None:
        """Use LeRobotDataset-style ``stats`` (``dataset.meta.stats``) for ``observation.state`` / ``action``:
        ``mean``/``std`` for π0, ``q01``/``q99`` for π0.5 (lerobot's defaults), each of 8 values."""
        processing.check_stats(stats, where="set_normalization")
        self.preprocessor = processing.replace_stats(self.preprocessor, stats)
        self.postprocessor = processing.replace_stats(self.postprocessor, stats)

    @property
    def needs_normalization(self) -> bool:
        """True while the pre-processor has no statistics (identity), e.g. a lerobot checkpoint without
        saved processors or one loaded with ``fresh_stats=True``."""
        return not self.normalization_stats()

    def fit_normalization(
        self,
        state: torch.Tensor,
        action: torch.Tensor,
        action_is_pad: torch.Tensor | None = None,
        wrench: torch.Tensor | None = None,
    ) -> dict[str, dict[str, torch.Tensor]]:
        """Set the statistics from data: ``state (N, 8)``, ``action (N, H, 8)`` (padded steps excluded);
        π takes no wrench."""
        check_pose("fit_normalization: state", state, 2)
        check_pose("fit_normalization: action", action, 3)
        steps = action.reshape(-1, POSE_DIM)
        if action_is_pad is not None:
            steps = steps[~action_is_pad.reshape(-1).bool()]
        stats = {
            STATE_KEY: processing.describe_stats(state.float()),
            ACTION_KEY: processing.describe_stats(steps.float()),
        }
        self.set_normalization(stats)
        return stats

    # --- inputs ------------------------------------------------------------------------------
    def _frame(self, batch: Batch) -> tuple[dict[str, Any], torch.Tensor]:
        return lerobot_frame(batch, self.config.cameras, self.name)

    def _noise(self, batch_size: int, seed: int | None) -> torch.Tensor | None:
        seed = self.config.noise_seed if seed is None else seed
        if seed is None:
            return None
        cfg = self.policy.config
        g = torch.Generator().manual_seed(seed)
        noise = torch.randn(batch_size, cfg.chunk_size, cfg.max_action_dim, generator=g)
        return noise.to(self.device)

    # --- running it --------------------------------------------------------------------------
    def infer(self, batch: Batch, *, seed: int | None = None) -> RFMOutput:
        """One ``predict_action_chunk`` call → chunk ``(B, H_a, 8)``, prefix tokens ``(B, S, D)`` + mask
        ``(B, S)``, action-expert latent ``(B, chunk_size, D_a)``; all on the model's device, float32.

        Flow matching starts from noise: with ``seed`` (or ``config.noise_seed``) the noise comes from a
        generator seeded with it, so equal seeds give identical chunks; otherwise from torch's global RNG.
        Runs in eval mode and restores the module's mode afterwards.
        """
        frame, state = self._frame(batch)
        processed = self.preprocessor(frame)
        noise = self._noise(state.shape[0], seed)
        kwargs = {"noise": noise} if noise is not None else {}
        with self._capture.capture() as record, self.inference():
            normalized = self.policy.predict_action_chunk(processed, **kwargs)
            raw = self.postprocessor(normalized)
        if record.prefix_passes != 1 or record.mask_calls != 1 or record.expert_states is None:
            raise RuntimeError(
                f"{self.name} backend: expected one prefix pass per inference, saw {record.prefix_passes} "
                f"(embed_prefix calls {record.mask_calls}, expert calls {record.expert_calls}); "
                "lerobot's sample_actions changed"
            )
        tokens = record.prefix_states.float().clone()
        mask = record.prefix_mask.bool().clone()
        chunk = to_tcp_chunk(raw[:, : self.chunk_length].float().to(tokens.device), state.to(tokens.device))
        latent = record.expert_states[:, -self.policy.config.chunk_size :].float().clone()
        return self.output(chunk.clone(), tokens, mask, latent)

    def training_loss(self, batch: Batch) -> torch.Tensor:
        """lerobot's flow-matching loss (``PI0Pytorch.forward``: MSE between predicted and true velocity) on
        ``batch["action"]`` ``(B, H, 8)`` absolute TCP targets, normalised by lerobot's processor.

        ``H`` may be shorter than ``chunk_size``: the chunk is padded with its last action and those steps
        marked as padding. ``batch["action_is_pad"]`` ``(B, H)`` (lerobot ``delta_timestamps``) excludes
        steps from the loss; lerobot's own ``PI0Policy.forward`` ignores it. Without padding this equals
        ``policy.forward(batch)[0]`` for the same RNG state.
        """
        from lerobot.utils.constants import OBS_LANGUAGE_ATTENTION_MASK, OBS_LANGUAGE_TOKENS

        frame, state = self._frame(batch)
        frame[ACTION_KEY], pad = action_targets(
            batch, state.shape[0], self.policy.config.chunk_size, self.name
        )
        processed = self.preprocessor(frame)
        policy = self.policy
        images, img_masks = policy._preprocess_images(processed)
        tokens, masks = processed[OBS_LANGUAGE_TOKENS], processed[OBS_LANGUAGE_ATTENTION_MASK]
        actions = policy.prepare_action(processed)
        noise = policy.model.sample_noise(actions.shape, actions.device)
        time = policy.model.sample_time(actions.shape[0], actions.device)
        if self.variant == "pi0":
            state_in = policy.prepare_state(processed)
            losses = policy.model.forward(images, img_masks, tokens, masks, state_in, actions, noise, time)
        else:
            losses = policy.model.forward(images, img_masks, tokens, masks, actions, noise, time)
        losses = losses[:, :, :POSE_DIM]
        if not pad.any():
            return losses.mean()
        weight = (~pad).to(losses.device, losses.dtype)[..., None]
        return (losses * weight).sum() / (weight.sum() * POSE_DIM).clamp_min(1.0)

    def make_fake_batch(
        self, batch_size: int = 1, *, with_actions: bool = False, seed: int = 0
    ) -> dict[str, Any]:
        """Random images at the model's resolution, a plausible TCP state, a wrench (unused by π, kept for
        FP2's later stages), instructions; with ``with_actions`` a smooth ``(B, chunk_size, 8)`` chunk."""
        cfg = self.policy.config
        return fake_batch(
            batch_size,
            self.config.cameras,
            cfg.image_resolution,
            cfg.chunk_size if with_actions else None,
            seed,
        )

    # --- persistence -------------------------------------------------------------------------
    def save(self, directory: str | os.PathLike[str]) -> None:
        """Atomically write lerobot's ``save_pretrained`` layout (config.json + model.safetensors + the
        processors) plus ``tokenizer/`` and ``fp2_backend.json`` (the core adds ``adapter/``)."""
        meta = {
            "format": ckpt.META_FORMAT,
            "fp2_version": fp2.__version__,
            "backend": self.name,
            "config": config_to_dict(self.config),
            "action_layout": list(self.action_layout.names),
            "tokenizer": ckpt.TOKENIZER_DIR,
            "base_checkpoint": self.checkpoint_path,
        }
        ckpt.write_directory(
            Path(directory),
            policy=self.policy,
            state_dict=self.policy.state_dict(),
            processors=(self.preprocessor, self.postprocessor),
            tokenizer=self.tokenizer,
            meta=meta,
        )

    @classmethod
    def load(
        cls,
        directory: str | os.PathLike[str],
        *,
        adapter: str | os.PathLike[str] | None = None,
        tokenizer_dir: str | os.PathLike[str] | None = None,
        fresh_stats: bool = False,
        **overrides: Any,
    ) -> PiBackend:
        """Load a local lerobot policy directory (``save_pretrained`` layout), offline.

        Works for directories written by :meth:`save` and for lerobot-trained π0/π0.5 checkpoints. The
        tokenizer comes from ``tokenizer_dir``, else ``<dir>/tokenizer``, else ``<dir>``. Normalisation
        statistics come from lerobot's saved processors when present (else identity, with a warning);
        ``fresh_stats=True`` ignores them (a base checkpoint whose statistics are not for 8-D TCP data,
        before :meth:`fit_normalization` on the user's demonstrations).
        A peft adapter is attached from ``adapter`` or ``<dir>/adapter``. ``overrides`` as in :meth:`create`,
        plus ``architecture``: a :class:`TinyPiArchitecture` for a checkpoint without ``fp2_backend.json``
        whose sizes lerobot's config cannot name (FP2's tiny test model saved with lerobot's own API).
        """
        if not cls.variant:  # PiBackend.load: the checkpoint's config.json says which
            kind = ckpt.check_layout(Path(directory), None)["type"]
            return _BACKENDS[kind].load(
                directory, adapter=adapter, tokenizer_dir=tokenizer_dir, fresh_stats=fresh_stats, **overrides
            )
        with ckpt.hub_offline():
            return cls._load(Path(directory), adapter, tokenizer_dir, fresh_stats, overrides)

    @classmethod
    def _load(
        cls,
        d: Path,
        adapter: str | os.PathLike[str] | None,
        tokenizer_dir: str | os.PathLike[str] | None,
        fresh_stats: bool,
        overrides: dict[str, Any],
    ) -> PiBackend:
        ckpt.check_layout(d, cls.variant)
        meta = ckpt.read_meta(d)
        if meta is not None and meta.get("backend") != cls.variant:
            raise CheckpointError(
                f"checkpoint {d}: written by backend {meta.get('backend')!r}, not {cls.variant!r}"
            )
        base = ckpt.read_policy_config(d, cls.variant)
        architecture = overrides.pop("architecture", None)
        fp2_side, policy_side = _split_overrides(overrides)
        if meta is not None and architecture is not None:
            raise ConfigError(
                f"{cls.variant} backend: checkpoint {d} fixes the architecture in {ckpt.META_FILE}"
            )
        if meta is not None:
            try:
                config = config_from_dict(PiBackendConfig, meta["config"], where=f"{d}/{ckpt.META_FILE}")
            except (ConfigError, KeyError) as e:
                raise CheckpointError(f"checkpoint {d}: bad {ckpt.META_FILE}: {e}") from e
        else:
            cameras = ckpt.cameras_of(base) or PiBackendConfig.cameras
            config = PiBackendConfig(variant=cls.variant, cameras=cameras, tiny=architecture)
        config = dataclasses.replace(config, **fp2_side)
        tokenizer = processing.load_tokenizer(processing.find_tokenizer_dir(d, tokenizer_dir))
        policy_config = ckpt.make_policy_config(config, base, policy_side)
        policy = ckpt.build_policy(cls.variant, policy_config, config.tiny)
        ckpt.load_weights(policy, d)
        if (d / processing.PREPROCESSOR_FILE).is_file() and not fresh_stats:
            pre, post = processing.load_processors(d, tokenizer, policy.config.device)
            try:
                processing.check_stats(
                    processing.normalizer_stats(pre), where=f"checkpoint {d}", required=False
                )
            except ValueError as e:
                raise CheckpointError(
                    f"{e}. To start stage 1 from this checkpoint on TCP data, load it with fresh_stats=True "
                    "and call fit_normalization()"
                ) from e
        else:
            if not fresh_stats:
                warnings.warn(
                    f"checkpoint {d} has no {processing.PREPROCESSOR_FILE}: state/action normalisation is "
                    "the identity until set_normalization() / fit_normalization() is called",
                    stacklevel=3,
                )
            pre, post = processing.build_processors(cls.variant, policy.config, tokenizer)
        backend = cls(config, policy, tokenizer, pre, post, checkpoint_path=str(d.resolve()))
        if adapter is not None:  # else the core attaches <dir>/adapter/ when there is one
            lora.load_lora_adapter(backend, adapter)
        return backend.eval()


class Pi0Backend(PiBackend):
    """π0 (lerobot ``PI0Policy``): prefix = SigLIP image tokens + instruction; the state enters the expert."""

    name = "pi0"
    variant = "pi0"


class Pi05Backend(PiBackend):
    """π0.5 (lerobot ``PI05Policy``): prefix = SigLIP image tokens + a prompt with the discretised state."""

    name = "pi05"
    variant = "pi05"


_BACKENDS: dict[str, type[PiBackend]] = {"pi0": Pi0Backend, "pi05": Pi05Backend}


__all__ = ["BatchError", "Pi0Backend", "Pi05Backend", "PiBackend"]

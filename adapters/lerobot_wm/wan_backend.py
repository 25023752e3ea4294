"""``WanPolicyBackend``: what LingBot-VA and FastWAM, lerobot's two Wan2.2 world models, share behind FP2.

Both hold frozen Wan2.2 sub-models (VAE, UMT5 text encoder, tokenizer:
:mod:`~fp2_adapters.lerobot_wm.wan_frozen`) outside the policy's weights. A checkpoint bundles them (``vae/``,
``text_encoder/``, ``tokenizer/``) when the backend built or loaded them itself or its config says
``bundle_frozen``; otherwise ``fp2/`` records the local directory they come from. Both read every camera as
``observation.images.<cam>``: one frame at inference, a clip of the current and future frames for their
video loss in training.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from fp2 import batch as batch_io
from fp2.backend import Batch
from fp2.config import config_from_dict
from fp2_adapters.lerobot_policy import LerobotPolicyBackend
from fp2_adapters.lerobot_wm.wan_frozen import WanFrozenParts

IMAGE_PREFIX = "observation.images."


class WanPolicyBackend(LerobotPolicyBackend):
    """A Wan2.2 world-model policy. A subclass implements :attr:`parts`, :meth:`_frozen_source`,
    :meth:`_clip_error` and :meth:`_load_policy` besides :class:`LerobotPolicyBackend`'s hooks."""

    def __init__(
        self,
        config: Any,
        policy: nn.Module,
        *,
        checkpoint_path: str | None = None,
        owns_frozen: bool = False,
    ) -> None:
        self.owns_frozen = owns_frozen
        """True when the frozen VAE/text encoder were built or loaded from a checkpoint (saved with it)."""
        super().__init__(config, policy, checkpoint_path=checkpoint_path)

    @classmethod
    def build_tiny(
        cls, cameras: tuple[str, ...] = ("global", "wrist"), **config_overrides: Any
    ) -> WanPolicyBackend:
        """A tiny random policy offline (its transformers, VAE and text encoder random) reading ``cameras``;
        ``config_overrides`` set the backend config's fields."""
        config = config_from_dict(cls.config_class, config_overrides, where=f"{cls.policy_type} config")
        return cls(config, cls._tiny_policy(tuple(cameras)), owns_frozen=True)

    @classmethod
    def _tiny_policy(cls, cameras: tuple[str, ...]) -> nn.Module:
        """The tiny random lerobot policy of :meth:`build_tiny`, with its frozen modules."""
        raise NotImplementedError(f"{cls.__name__}._tiny_policy")

    @property
    def parts(self) -> WanFrozenParts:
        """The frozen VAE, text encoder and tokenizer the policy holds."""
        raise NotImplementedError(f"{type(self).__name__}.parts")

    def _frozen_source(self) -> str | None:
        """The local directory the frozen modules come from when they are not bundled (``fp2/`` meta)."""
        raise NotImplementedError(f"{type(self).__name__}._frozen_source")

    # --- inputs ----------------------------------------------------------------------------------
    def _clip_error(self, key: str, img: torch.Tensor) -> str | None:
        """Why ``img`` (float, from ``batch[key]``) is not a training clip; None when it is one."""
        raise NotImplementedError(f"{type(self).__name__}._clip_error")

    def _images(self, batch: Batch, b: int, *, clips: bool) -> dict[str, torch.Tensor]:
        """``observation.images.<cam>`` → float in [0, 1] on the device: ``(B, 3, H, W)`` (frame 0 of a clip),
        or with ``clips`` the ``(B, T, 3, H, W)`` clips training needs (checked by :meth:`_clip_error`)."""
        out = {}
        for cam in self.camera_names:
            key = f"{IMAGE_PREFIX}{cam}"
            img = batch_io.camera_image(batch, cam, b, backend=self.name, allow_clip=True)
            img = batch_io.unit_float(img)
            if clips:
                message = self._clip_error(key, img)
                if message is not None:
                    raise batch_io.BatchError(message)
            elif img.ndim == 5:
                img = img[:, 0]
            out[key] = img.to(self.device)
        return out

    # --- persistence -----------------------------------------------------------------------------
    def _bundles_frozen(self) -> bool:
        return self.owns_frozen or self.config.bundle_frozen

    def _fp2_meta(self) -> dict[str, Any]:
        return {"frozen": "bundled" if self._bundles_frozen() else self._frozen_source()}

    def _save_extras(self, directory: Path) -> None:
        from fp2_adapters.lerobot_wm.wan_frozen import save_parts

        if self._bundles_frozen():
            save_parts(self.parts, directory)

    @classmethod
    def _load_policy(cls, config: Any, policy_config: Any, directory: Path, bundled: bool) -> nn.Module:
        """The policy of checkpoint ``directory`` with its weights and frozen modules (bundled in it, or from
        the local directory its config names), offline; ``policy_config`` is lerobot's ``config.json``."""
        raise NotImplementedError(f"{cls.__name__}._load_policy")

    @classmethod
    def load(cls, directory: str | os.PathLike[str], **config_overrides: Any) -> WanPolicyBackend:
        """Rebuild from :meth:`save`'s directory offline (``config_overrides`` set backend config fields);
        frozen modules from the checkpoint if bundled, else from the local directory its config names."""
        from fp2_adapters.groot.build import read_lerobot_config
        from fp2_adapters.lerobot_wm.wan_frozen import has_parts

        d = Path(directory)
        config, _, stats = cls.read_fp2(d, config_overrides)
        policy_config = read_lerobot_config(d, cls.policy_type)
        if not torch.cuda.is_available():
            policy_config.device = "cpu"
        bundled = has_parts(d)
        policy = cls._load_policy(config, policy_config, d, bundled)
        backend = cls(config, policy, checkpoint_path=str(d), owns_frozen=bundled)
        return backend.loaded(stats, d)

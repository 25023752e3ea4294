"""The base of the lerobot-policy backends (GR00T, LingBot-VA, FastWAM): lerobot's checkpoint layout and
FP2's action normalisation, written once.

A checkpoint directory is what lerobot's ``save_pretrained`` writes — ``config.json`` (the policy config,
``type`` = the policy name) + ``model.safetensors`` (the policy's weights) — plus ``fp2/``: an
:mod:`fp2.checkpoint` holding the backend's config and the :class:`TcpDeltaCodec` statistics. A directory
without ``fp2/`` (a policy saved by lerobot itself, e.g. fine-tuned with ``lerobot-train``) loads with the
backend's default config and unfitted statistics; :attr:`needs_normalization` then tells stage 1 to fit
them on the demonstrations. A LoRA adapter is the core's (``<dir>/adapter/``, :func:`fp2.lora.persist_lora`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, ClassVar

from fp2.backend import RFMBackend
from fp2.checkpoint import CheckpointError, atomic_directory, read_checkpoint, write_checkpoint
from fp2.config import ConfigError, config_from_dict, config_to_dict
from fp2_adapters.groot.tcp_codec import CodecNormalization, TcpDeltaCodec

FP2_DIR = "fp2"


class LerobotPolicyBackend(CodecNormalization, RFMBackend):
    """A lerobot policy as an FP2 backend; ``module`` is the policy (or its peft wrapper).

    A subclass sets ``checkpoint_type`` (of ``fp2/``), ``policy_type`` (lerobot's ``config.json`` type) and
    ``config_class`` (its backend config dataclass), stores ``config``, ``codec`` and ``checkpoint_path``, and
    may extend :meth:`_fp2_config`, :meth:`_fp2_meta` and :meth:`_save_extras`.
    """

    checkpoint_type: ClassVar[str]
    policy_type: ClassVar[str]
    config_class: ClassVar[type]
    config: Any
    codec: TcpDeltaCodec

    @property
    def policy(self) -> Any:
        """The lerobot policy (inside the peft wrapper when LoRA-adapted)."""
        return self.model

    @property
    def needs_normalization(self) -> bool:
        return not self.fitted_stats

    # --- persistence -----------------------------------------------------------------------------
    def _fp2_config(self) -> dict[str, Any]:
        """What ``fp2/config.json`` holds under ``config``."""
        return {"backend": config_to_dict(self.config)}

    def _fp2_meta(self) -> dict[str, Any]:
        return {}

    def _save_extras(self, directory: Path) -> None:
        """Write what else the checkpoint needs (tokenizer, frozen modules) into ``directory``."""

    def save(self, directory: str | os.PathLike[str]) -> None:
        """Atomically write lerobot's layout + ``fp2/`` + the subclass's extras (see the module doc)."""
        from fp2_adapters.groot.build import write_lerobot_layout

        with atomic_directory(Path(directory)) as tmp:
            write_lerobot_layout(tmp, self.policy.config, self.policy.state_dict())
            write_checkpoint(
                tmp / FP2_DIR,
                type=self.checkpoint_type,
                config=self._fp2_config(),
                state_dict=self.codec.stats(),
                meta={"base_checkpoint": self.checkpoint_path, **self._fp2_meta()},
            )
            self._save_extras(tmp)

    @classmethod
    def read_fp2(
        cls, directory: Path, overrides: dict[str, Any]
    ) -> tuple[Any, dict[str, Any], dict[str, Any] | None]:
        """``(backend config, fp2 config dict, codec stats)`` of a checkpoint, ``overrides`` applied to the
        backend config; without ``fp2/`` the defaults, ``{}`` and None (a checkpoint lerobot saved)."""
        what = f"{cls.policy_type} checkpoint {directory}"
        if not (directory / FP2_DIR).is_dir():
            try:
                return config_from_dict(cls.config_class, overrides, where=what), {}, None
            except ConfigError as e:
                raise CheckpointError(f"{what}: {e}") from e
        ckpt = read_checkpoint(directory / FP2_DIR, expected_type=cls.checkpoint_type)
        try:
            values = {**ckpt.config["backend"], **overrides}
            config = config_from_dict(cls.config_class, values, where=f"{directory}/{FP2_DIR}")
        except (ConfigError, KeyError) as e:
            raise CheckpointError(f"{what}: invalid fp2 config ({e})") from e
        return config, ckpt.config, ckpt.state_dict

    def set_codec_stats(self, stats: dict[str, Any] | None, directory: Path) -> None:
        """Codec statistics read by :meth:`read_fp2` (None: unfitted, :attr:`needs_normalization`)."""
        if stats is None:
            self.fitted_stats = False
            return
        try:
            self.codec.set_stats(**stats)
        except ValueError as e:
            raise CheckpointError(f"{self.policy_type} checkpoint {directory}: {e}") from e

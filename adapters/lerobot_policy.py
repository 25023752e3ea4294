"""The base of the lerobot-policy backends (GR00T, LingBot-VA, FastWAM): lerobot's checkpoint layout, FP2's
action normalisation, ``create`` and the backbone-pass counter, written once.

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

from torch import nn

from fp2.backend import RFMBackend
from fp2.checkpoint import CheckpointError, atomic_directory, read_checkpoint, write_checkpoint
from fp2.config import ConfigError, config_from_dict, config_to_dict
from fp2_adapters.groot.tcp_codec import CodecNormalization, TcpDeltaCodec

FP2_DIR = "fp2"


class LerobotPolicyBackend(CodecNormalization, RFMBackend):
    """A lerobot policy as an FP2 backend; ``module`` is the policy (or its peft wrapper).

    A subclass sets ``policy_type`` (lerobot's ``config.json`` type; it is also the backend's ``name`` and
    gives ``checkpoint_type`` ``fp2.<policy_type>`` of ``fp2/``) and ``config_class`` (its backend config
    dataclass), implements :meth:`build_tiny`, :meth:`load` and :meth:`_counted_module` (may extend
    :meth:`_count`), and may extend :meth:`_fp2_config`, :meth:`_fp2_meta` and :meth:`_save_extras`.
    """

    checkpoint_type: ClassVar[str]
    policy_type: ClassVar[str]
    config_class: ClassVar[type]
    config: Any
    codec: TcpDeltaCodec

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "policy_type" in cls.__dict__:
            cls.name = cls.policy_type
            cls.checkpoint_type = f"fp2.{cls.policy_type}"

    def __init__(self, config: Any, policy: nn.Module, *, checkpoint_path: str | None = None) -> None:
        self.config = config
        self.checkpoint_path = checkpoint_path
        self._module: nn.Module = policy
        self._forward_passes = 0
        self._hooked: int | None = None
        self._hook_counter()
        self.codec = TcpDeltaCodec(self.chunk_length)

    # --- construction ----------------------------------------------------------------------------
    load_takes_overrides = True  # create(checkpoint=..., **overrides) passes them to load

    @classmethod
    def build_random(cls, *, tiny: bool, **overrides: Any) -> LerobotPolicyBackend:
        """Only ``tiny=True`` (full-size weights cannot be built offline): :meth:`build_tiny`."""
        if not tiny:
            raise ConfigError(
                f"{cls.__name__}.create: give a local checkpoint directory (saved by this backend or by "
                "lerobot) or tiny=True; full-size weights cannot be built offline"
            )
        return cls.build_tiny(**overrides)

    @classmethod
    def build_tiny(cls, **overrides: Any) -> LerobotPolicyBackend:
        """A tiny random policy (torch's RNG is seeded by :meth:`create`); ``overrides`` set config fields."""
        raise NotImplementedError(f"{cls.__name__}.build_tiny")

    # --- counting backbone passes ----------------------------------------------------------------
    def _counted_module(self) -> nn.Module:
        """The submodule whose forward is the pass :attr:`num_forward_calls` counts."""
        raise NotImplementedError(f"{type(self).__name__}._counted_module")

    def _count(self, kwargs: dict[str, Any]) -> None:
        """Before each forward of :meth:`_counted_module` (its keyword arguments): count it."""
        self._forward_passes += 1

    def _module_changed(self) -> None:
        self._hook_counter()

    def _hook_counter(self) -> None:
        target = self._counted_module()
        if self._hooked == id(target):  # the same submodule inside a new peft wrapper: hooked already
            return
        target.register_forward_pre_hook(lambda _m, _args, kwargs: self._count(kwargs), with_kwargs=True)
        self._hooked = id(target)

    @property
    def num_forward_calls(self) -> int:  # type: ignore[override]
        """Backbone passes so far (see :meth:`_counted_module`)."""
        return self._forward_passes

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

    def loaded(self, stats: dict[str, Any] | None, directory: Path) -> LerobotPolicyBackend:
        """Finish :meth:`load`: the codec statistics :meth:`read_fp2` read (None: unfitted,
        :attr:`needs_normalization`), eval mode."""
        if stats is None:
            self.fitted_stats = False
        else:
            try:
                self.codec.set_stats(**stats)
            except ValueError as e:
                raise CheckpointError(f"{self.policy_type} checkpoint {directory}: {e}") from e
        self.eval()
        return self

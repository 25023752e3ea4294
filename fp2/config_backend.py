"""``ConfigBackend``: create / save / load, written once, for a backend fixed by one config dataclass.

The model's shape is one frozen dataclass (:mod:`fp2.config`) and its weights one module, so a checkpoint is
an :mod:`fp2.checkpoint` directory: ``config.json`` (type :attr:`ConfigBackend.checkpoint_type`, the config,
``meta``), ``model.safetensors`` and, when the backend has data statistics, ``stats.safetensors``. A subclass
says what is specific to its model through small hooks; a LoRA adapter is the core's as for every backend.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, ClassVar

import torch

from fp2.backend import RFMBackend
from fp2.checkpoint import Checkpoint, CheckpointError, read_checkpoint, write_checkpoint
from fp2.config import ConfigError, config_from_dict, config_to_dict


class ConfigBackend(RFMBackend):
    """An :class:`RFMBackend` whose ``config`` (a ``config_class``) fixes the model.

    A subclass sets ``name``, ``config_class`` and ``checkpoint_type``, implements :meth:`default_config`
    and :meth:`from_checkpoint`, and may extend :meth:`build` (default ``cls(config)``; the core's
    :meth:`~fp2.backend.RFMBackend.create` calls it through :meth:`build_random`),
    :meth:`checkpoint_state`, :meth:`checkpoint_stats`, :meth:`checkpoint_meta` and
    :meth:`checkpoint_files`.
    """

    config_class: ClassVar[type]
    checkpoint_type: ClassVar[str]
    config: Any

    # --- construction ------------------------------------------------------------------------
    @classmethod
    def default_config(cls, tiny: bool) -> Any:
        """The config :meth:`create` starts from (``tiny``: a small one for tests and ``--tiny``)."""
        raise NotImplementedError(f"{cls.__name__}.default_config")

    @classmethod
    def build(cls, config: Any) -> ConfigBackend:
        """A random model for ``config`` (torch's RNG is seeded by :meth:`~fp2.backend.RFMBackend.create`)."""
        return cls(config)  # type: ignore[call-arg]

    @classmethod
    def build_random(cls, *, tiny: bool, **overrides: Any) -> ConfigBackend:
        """The :meth:`default_config` with ``overrides`` (config fields) applied, built by :meth:`build`."""
        values = {**config_to_dict(cls.default_config(tiny)), **overrides}
        return cls.build(config_from_dict(cls.config_class, values, where=f"{cls.name} config"))

    # --- persistence -------------------------------------------------------------------------
    def checkpoint_state(self) -> dict[str, torch.Tensor]:
        """The tensors of ``model.safetensors`` (default: the plain model's state dict)."""
        return self.model.state_dict()

    def checkpoint_stats(self) -> dict[str, torch.Tensor]:
        """Data statistics for ``stats.safetensors`` (default: none)."""
        return {}

    def checkpoint_meta(self) -> dict[str, Any]:
        """``meta`` of ``config.json`` (default: the checkpoint this backend was loaded from)."""
        return {"base_checkpoint": self.checkpoint_path}

    def checkpoint_files(self) -> dict[str, bytes]:
        """Further files, by path inside the directory (default: none)."""
        return {}

    def save(self, directory: str | os.PathLike[str]) -> None:
        """Atomically write the checkpoint (see the module docstring); the core adds ``adapter/``."""
        write_checkpoint(
            directory,
            type=self.checkpoint_type,
            config=config_to_dict(self.config),
            state_dict=self.checkpoint_state(),
            stats=self.checkpoint_stats(),
            meta=self.checkpoint_meta(),
            extra_files=self.checkpoint_files(),
        )

    @classmethod
    def from_checkpoint(cls, config: Any, checkpoint: Checkpoint, directory: Path) -> ConfigBackend:
        """The backend for a read checkpoint: its model built for ``config``, its tensors loaded (strictly,
        e.g. :func:`fp2.checkpoint.load_state_strict`), its statistics set (``directory`` for messages)."""
        raise NotImplementedError(f"{cls.__name__}.from_checkpoint")

    @classmethod
    def load(cls, directory: str | os.PathLike[str]) -> ConfigBackend:
        """Rebuild from :meth:`save`'s directory offline; checks the type, the config and every tensor."""
        d = Path(directory)
        ckpt = read_checkpoint(d, expected_type=cls.checkpoint_type)
        try:
            config = config_from_dict(cls.config_class, ckpt.config, where=f"{d}/config.json")
        except (ConfigError, ValueError) as e:
            raise CheckpointError(f"checkpoint {d}: bad {cls.config_class.__name__} ({e})") from e
        backend = cls.from_checkpoint(config, ckpt, d)
        backend.checkpoint_path = str(d.resolve())
        backend.eval()
        return backend

"""LoRA for any backend, through peft (stage 1 task adaptation), kept in peft's own on-disk format.

These helpers operate on ``backend.module`` only, so every adapter (toy, π0, GR00T, …) reuses them.
A backend supports LoRA when its ``module`` property has a setter (the helpers swap in the
``peft.PeftModel`` wrapper and back) and ``lora_target_modules`` names its attention/MLP linears. If it
has a ``checkpoint_path`` attribute, that base checkpoint is recorded as ``base_model_name_or_path`` in
the adapter's ``adapter_config.json``.

:func:`persist_lora` is where an adapted backend's checkpoint is made, once for every backend: its own
``save`` writes the plain model, the adapter goes to ``<dir>/adapter/``, and ``load`` attaches it again.

Example::

    backend = apply_lora(ToyBackend.create(tiny=True), rank=8, alpha=16)
    ...  # train: only ``lora_`` parameters require grad
    save_lora_adapter(backend, "runs/stage1/adapter")   # adapter_config.json + adapter_model.safetensors
    fresh = load_lora_adapter(ToyBackend.create(tiny=True), "runs/stage1/adapter")
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import torch

from fp2.atomic_io import write_files
from fp2.checkpoint import CheckpointError, atomic_directory

# lerobot 0.6.1 pins transformers < 5.6; peft 0.22 warns about it on import. The pair is tested together.
warnings.filterwarnings("ignore", message="Support for Transformers < 5.6", category=FutureWarning)

ADAPTER_CONFIG_FILE = "adapter_config.json"
ADAPTER_DIR = "adapter"
"""Where a saved backend keeps its LoRA adapter: ``<checkpoint>/adapter/`` in peft's format."""
_LORA_MARK = "lora_"
_PEFT_BASE_LAYER = ".base_layer."


def is_lora_wrapped(module: torch.nn.Module) -> bool:
    """True if ``module`` is a ``peft.PeftModel`` (peft is not imported just to answer no)."""
    if "peft" not in sys.modules:
        return False
    import peft

    return isinstance(module, peft.PeftModel)


def _set_module(backend: Any, module: torch.nn.Module) -> None:
    try:
        backend.module = module
    except AttributeError as e:
        raise TypeError(
            f"{type(backend).__name__}.module has no setter; a backend needs one to be LoRA-adapted "
            "(the LoRA helpers replace it with the peft wrapper)"
        ) from e


def apply_lora(
    backend: Any,
    rank: int = 8,
    alpha: float = 16,
    dropout: float = 0.0,
    target_modules: tuple[str, ...] | list[str] | None = None,
) -> Any:
    """Wrap ``backend.module`` with ``peft.get_peft_model`` and make the backend use the wrapper.

    ``target_modules`` defaults to ``backend.lora_target_modules`` (module-name suffixes). Base weights
    are frozen by peft; only ``lora_`` parameters require grad. Returns the same backend object.
    """
    import peft

    if rank < 1:
        raise ValueError(f"apply_lora: rank must be >= 1, got {rank}")
    module = backend.module
    if is_lora_wrapped(module):
        raise ValueError(f"apply_lora: {type(backend).__name__} already has a LoRA adapter (merge_lora it)")
    targets = list(target_modules if target_modules is not None else backend.lora_target_modules)
    if not targets:
        raise ValueError(f"apply_lora: {type(backend).__name__} names no lora_target_modules")
    config = peft.LoraConfig(r=rank, lora_alpha=alpha, lora_dropout=dropout, target_modules=targets)
    wrapped = peft.get_peft_model(module, config)
    reference = getattr(backend, "checkpoint_path", None)
    if reference:
        wrapped.peft_config["default"].base_model_name_or_path = str(reference)
    _set_module(backend, wrapped)
    return backend


def lora_parameter_names(module: torch.nn.Module) -> list[str]:
    """Names of the LoRA parameters in ``module`` (empty for an un-adapted module)."""
    return [name for name, _ in module.named_parameters() if _LORA_MARK in name]


def count_lora_modules(module: torch.nn.Module) -> int:
    """How many sub-modules peft wrapped with LoRA layers (``fp2 inspect``'s ``lora_modules``)."""
    from peft.tuners.lora import LoraLayer

    return sum(1 for m in module.modules() if isinstance(m, LoraLayer))


def unwrap(module: torch.nn.Module) -> torch.nn.Module:
    """The backend's own model inside a peft wrapper (LoRA layers still injected), else ``module``."""
    return module.get_base_model() if is_lora_wrapped(module) else module  # type: ignore[operator]


def base_state_dict(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The base weights under the un-adapted module's names (LoRA tensors dropped, peft's
    ``base_layer.`` infix removed), loadable into a fresh backend module. Unmerged LoRA is not folded in."""
    state = unwrap(module).state_dict()
    return {k.replace(_PEFT_BASE_LAYER, "."): v for k, v in state.items() if _LORA_MARK not in k}


def merge_lora(backend: Any) -> Any:
    """Fold the LoRA weights into the base linears and give the backend its plain module back."""
    module = backend.module
    if not is_lora_wrapped(module):
        raise ValueError(f"merge_lora: {type(backend).__name__} has no LoRA adapter to merge")
    _set_module(backend, module.merge_and_unload())
    return backend


def lora_adapter_files(backend: Any) -> dict[str, bytes]:
    """The adapter as peft writes it (``save_pretrained``), as ``{relative path: bytes}``.

    For embedding the adapter in a larger atomic checkpoint write (``write_checkpoint(extra_files=...)``).
    """
    module = backend.module
    if not is_lora_wrapped(module):
        raise ValueError(f"{type(backend).__name__} has no LoRA adapter to save; call apply_lora() first")
    with tempfile.TemporaryDirectory(prefix="fp2-lora-") as tmp:
        # save_embedding_layers=False: "auto" would query the hub about the base model's vocabulary.
        module.save_pretrained(tmp, save_embedding_layers=False)
        return {str(p.relative_to(tmp)): p.read_bytes() for p in sorted(Path(tmp).rglob("*")) if p.is_file()}


def save_lora_adapter(backend: Any, directory: str | os.PathLike[str]) -> Path:
    """Atomically write the backend's adapter to ``directory`` in peft's format."""
    files = lora_adapter_files(backend)
    target = Path(directory)
    with atomic_directory(target) as tmp:
        write_files(tmp, files)
    return target


def load_lora_adapter(backend: Any, directory: str | os.PathLike[str], *, trainable: bool = False) -> Any:
    """Attach a peft adapter saved by :func:`save_lora_adapter` to the backend's (un-adapted) module.

    Raises :class:`CheckpointError` when the directory is not a peft adapter or does not fit the module.
    ``trainable=True`` keeps the LoRA weights trainable (to resume stage 1).
    """
    import peft

    d = Path(directory)
    if not (d / ADAPTER_CONFIG_FILE).is_file():
        raise CheckpointError(f"LoRA adapter {d}: missing {ADAPTER_CONFIG_FILE} (not a peft adapter dir)")
    module = backend.module
    if is_lora_wrapped(module):
        raise ValueError(f"load_lora_adapter: {type(backend).__name__} already has a LoRA adapter")
    config = peft.LoraConfig.from_pretrained(str(d))
    if config.peft_type != peft.PeftType.LORA:
        raise CheckpointError(f"LoRA adapter {d}: is a peft {config.peft_type} adapter, expected LORA")
    config.inference_mode = not trainable
    what = f"LoRA adapter {d} does not fit {type(backend).__name__}"
    try:
        wrapped = peft.PeftModel(module, config)  # injects the (still untrained) LoRA layers in place
    except (RuntimeError, ValueError, KeyError) as e:
        raise CheckpointError(f"{what}: {e}") from e
    try:
        wrapped.load_adapter(str(d), "default", is_trainable=trainable, strict_adapter_check="error")
    except (RuntimeError, ValueError, KeyError) as e:
        wrapped.unload()  # take the injected layers out again: the backend stays as it was
        raise CheckpointError(f"{what}: {e}") from e
    _set_module(backend, wrapped)
    return backend


@contextlib.contextmanager
def plain_model(backend: Any) -> Iterator[torch.nn.Module]:
    """Within the block ``backend.module`` is its own model with every LoRA layer swapped back for the
    layer it wraps (same parameter objects: base weights only, under the un-adapted names); afterwards the
    peft wrapper is back exactly as it was. A no-op for an un-adapted backend."""
    wrapped = backend.module
    if not is_lora_wrapped(wrapped):
        yield wrapped
        return
    from peft.tuners.lora import LoraLayer

    model = unwrap(wrapped)
    swaps = []
    for name, layer in list(model.named_modules()):
        if isinstance(layer, LoraLayer):
            parent_name, _, child = name.rpartition(".")
            swaps.append((model.get_submodule(parent_name), child, layer))
    for parent, child, layer in swaps:
        setattr(parent, child, layer.get_base_layer())
    backend._module = model
    try:
        yield model
    finally:
        for parent, child, layer in swaps:
            setattr(parent, child, layer)
        backend._module = wrapped


def persist_lora(cls: type) -> None:
    """Make ``cls.save`` / ``cls.load`` (as the class defines them) carry a LoRA adapter: ``save`` runs on
    the plain model (:func:`plain_model`) into a temporary directory, the adapter is added under
    :data:`ADAPTER_DIR` and the whole is swapped into place atomically; ``load`` attaches
    ``<dir>/adapter/`` when present and the loaded backend has none yet. Called for every
    :class:`fp2.backend.RFMBackend` subclass when it is defined."""
    own = cls.__dict__
    if "save" in own and not getattr(own["save"], "_fp2_persists_lora", False):
        cls.save = _saving_lora(own["save"])  # type: ignore[attr-defined]
    load = own.get("load")
    if isinstance(load, classmethod) and not getattr(load.__func__, "_fp2_persists_lora", False):
        cls.load = classmethod(_loading_lora(load.__func__))  # type: ignore[attr-defined]


def _saving_lora(save: Callable[..., None]) -> Callable[..., None]:
    @functools.wraps(save)
    def wrapper(self: Any, directory: str | os.PathLike[str], *args: Any, **kwargs: Any) -> None:
        if not is_lora_wrapped(self.module):
            save(self, directory, *args, **kwargs)
            return
        files = lora_adapter_files(self)
        with atomic_directory(Path(directory)) as tmp, plain_model(self):
            save(self, tmp, *args, **kwargs)
            write_files(tmp / ADAPTER_DIR, files)

    wrapper._fp2_persists_lora = True  # type: ignore[attr-defined]
    return wrapper


def _loading_lora(load: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(load)
    def wrapper(cls: type, directory: str | os.PathLike[str], *args: Any, **kwargs: Any) -> Any:
        backend = load(cls, directory, *args, **kwargs)
        adapter = Path(directory) / ADAPTER_DIR
        if (adapter / ADAPTER_CONFIG_FILE).is_file() and not is_lora_wrapped(backend.module):
            load_lora_adapter(backend, adapter)
            backend.eval()
        return backend

    wrapper._fp2_persists_lora = True  # type: ignore[attr-defined]
    return wrapper

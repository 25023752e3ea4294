"""Lazy package exports (PEP 562): a package lists its public names without importing their heavy modules.

Plugin packages are imported whenever ``fp2`` starts (their entry points are read to list what they
provide), so their ``__init__`` must not pull in torch or MuJoCo; the name is resolved on first use::

    __getattr__, __dir__ = lazy_exports(__name__, {"ToyBackend": "fp2_adapters.toy.backend"})

and a plugin registers a factory that imports its module only when it is called (:func:`lazy_factory`).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(
    package: str, exports: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``; ``exports`` maps each public name to its module."""
    table = dict(exports)

    def __getattr__(name: str) -> Any:
        module = table.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(module), name)

    def __dir__() -> list[str]:
        return sorted(table)

    return __getattr__, __dir__


def lazy_factory(target: str) -> Callable[..., Any]:
    """A callable that imports ``target`` (``"module:attribute.path"``) when it is called and calls it with
    the same arguments, so listing plugins imports no torch::

        BackendSpec(name="toy", factory=lazy_factory("fp2_adapters.toy.backend:ToyBackend.create"), ...)
    """
    module, sep, path = target.partition(":")
    if not sep or not module or not path:
        raise ValueError(f"lazy_factory: expected 'module:attribute.path', got {target!r}")

    def factory(*args: Any, **kwargs: Any) -> Any:
        obj: Any = importlib.import_module(module)
        for name in path.split("."):
            obj = getattr(obj, name)
        return obj(*args, **kwargs)

    factory.__qualname__ = factory.__name__ = f"lazy_factory({target!r})"
    return factory

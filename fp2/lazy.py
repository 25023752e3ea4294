"""Lazy package exports (PEP 562): a package lists its public names without importing their heavy modules.

Plugin packages are imported whenever ``fp2`` starts (their entry points are read to list what they
provide), so their ``__init__`` must not pull in torch or MuJoCo; the name is resolved on first use::

    __getattr__, __dir__ = lazy_exports(__name__, {"ToyBackend": "fp2_adapters.toy.backend"})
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

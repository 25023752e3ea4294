"""Registers π0 and π0.5 with FP2 through the ``fp2`` entry-point group (``pi = "fp2_adapters.pi.plugin"``).

Importing this module does not import lerobot (its π modules take ~12 s and ~1.2 GB to import); that
happens when a backend is built.
"""

from __future__ import annotations

import fp2.plugins
from fp2.lazy import lazy_factory
from fp2.plugins import BackendSpec


@fp2.plugins.hookimpl
def fp2_register_backends(register) -> None:  # type: ignore[no-untyped-def]
    register(
        BackendSpec(
            name="pi0",
            factory=lazy_factory("fp2_adapters.pi.backend:Pi0Backend.create"),
            description="π0 (lerobot PI0Policy): PaliGemma prefix tokens + flow-matching action expert",
        )
    )
    register(
        BackendSpec(
            name="pi05",
            factory=lazy_factory("fp2_adapters.pi.backend:Pi05Backend.create"),
            description="π0.5 (lerobot PI05Policy): prefix with discretised state + adaRMS action expert",
        )
    )

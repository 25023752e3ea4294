"""Registers the toy RFM with FP2 through the ``fp2`` entry-point group (``toy = "fp2_adapters.toy.plugin"``).

This module plus that one line is a complete backend plugin; a third-party adapter looks the same.
"""

from __future__ import annotations

import fp2.plugins
from fp2.lazy import lazy_factory
from fp2.plugins import BackendSpec


@fp2.plugins.hookimpl
def fp2_register_backends(register) -> None:  # type: ignore[no-untyped-def]
    register(
        BackendSpec(
            name="toy",
            factory=lazy_factory("fp2_adapters.toy.backend:ToyBackend.create"),
            description="Toy VLA (image patches + proprio + instruction → action queries), CPU-trainable",
        )
    )

"""Registers the toy RFM with FP2 through the ``fp2`` entry-point group (``toy = "fp2_adapters.toy.plugin"``).

This module plus that one line is a complete backend plugin; a third-party adapter looks the same.
"""

from __future__ import annotations

import fp2.plugins
from fp2.plugins import BackendSpec


def _create(checkpoint: str | None = None, tiny: bool = False, **overrides: object) -> object:
    # Imported here, when a backend is built: listing plugins must not import torch.
    from fp2_adapters.toy.backend import ToyBackend

    return ToyBackend.create(checkpoint=checkpoint, tiny=tiny, **overrides)


@fp2.plugins.hookimpl
def fp2_register_backends(register) -> None:  # type: ignore[no-untyped-def]
    register(
        BackendSpec(
            name="toy",
            factory=_create,
            description="Toy VLA (image patches + proprio + instruction → action queries), CPU-trainable",
        )
    )

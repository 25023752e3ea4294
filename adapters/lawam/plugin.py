"""Registers the LaWAM-style world-action model with FP2 through the ``fp2`` entry-point group
(``lawam = "fp2_adapters.lawam.plugin"``)."""

from __future__ import annotations

import fp2.plugins
from fp2.lazy import lazy_factory
from fp2.plugins import BackendSpec


@fp2.plugins.hookimpl
def fp2_register_backends(register) -> None:  # type: ignore[no-untyped-def]
    register(
        BackendSpec(
            name="lawam",
            factory=lazy_factory("fp2_adapters.lawam.backend:LawamBackend.create"),
            description="LaWAM-style world-action model (frozen encoder → latent subgoal → action expert)",
        )
    )

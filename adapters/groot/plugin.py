"""Registers GR00T N1.7 (lerobot) with FP2 through the ``fp2`` entry-point group
(``groot = "fp2_adapters.groot.plugin"``). Importing this module does not import lerobot."""

from __future__ import annotations

import fp2.plugins
from fp2.lazy import lazy_factory
from fp2.plugins import BackendSpec


@fp2.plugins.hookimpl
def fp2_register_backends(register) -> None:  # type: ignore[no-untyped-def]
    register(
        BackendSpec(
            name="groot",
            factory=lazy_factory("fp2_adapters.groot.backend:GrootBackend.create"),
            description="GR00T N1.7 via lerobot 0.6.1 (Qwen3-VL backbone + flow-matching DiT action head)",
        )
    )

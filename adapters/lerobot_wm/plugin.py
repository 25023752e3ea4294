"""Registers lerobot's world-model policies with FP2 through the ``fp2`` entry-point group
(``lerobot_wm = "fp2_adapters.lerobot_wm.plugin"``): ``lingbot_va`` and ``fastwam``. Importing this module
does not import lerobot."""

from __future__ import annotations

import fp2.plugins
from fp2.lazy import lazy_factory
from fp2.plugins import BackendSpec


@fp2.plugins.hookimpl
def fp2_register_backends(register) -> None:  # type: ignore[no-untyped-def]
    register(
        BackendSpec(
            name="lingbot_va",
            factory=lazy_factory("fp2_adapters.lerobot_wm.lingbot:LingbotBackend.create"),
            description="LingBot-VA via lerobot 0.6.1 (Wan2.2 world model: future frames, then actions)",
        )
    )
    register(
        BackendSpec(
            name="fastwam",
            factory=lazy_factory("fp2_adapters.lerobot_wm.fastwam:FastwamBackend.create"),
            description="FastWAM via lerobot 0.6.1 (Wan2.2 video DiT + action DiT, mixture of transformers)",
        )
    )

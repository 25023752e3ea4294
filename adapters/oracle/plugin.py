"""Registers the privileged ``oracle`` backend (``oracle = "fp2_adapters.oracle.plugin"`` in group ``fp2``).

The factory imports torch only when it runs, so listing plugins stays cheap.
"""

from __future__ import annotations

import fp2.plugins
from fp2.lazy import lazy_factory
from fp2.plugins import BackendSpec


@fp2.plugins.hookimpl
def fp2_register_backends(register) -> None:  # type: ignore[no-untyped-def]
    register(
        BackendSpec(
            name="oracle",
            factory=lazy_factory("fp2_adapters.oracle.backend:OracleBackend.create"),
            description=(
                "PRIVILEGED (sim diagnostics only): chunks of the world's camera-only plan — the upper bound "
                "of task-level motion; frozen image + plan-progress tokens"
            ),
        )
    )

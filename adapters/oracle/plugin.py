"""Registers the privileged ``oracle`` backend (``oracle = "fp2_adapters.oracle.plugin"`` in group ``fp2``).

The factory imports torch only when it runs, so listing plugins stays cheap.
"""

from __future__ import annotations

from typing import Any

import fp2.plugins
from fp2.plugins import BackendSpec


def _create(**kwargs: Any) -> Any:
    from fp2_adapters.oracle.backend import OracleBackend

    return OracleBackend.create(**kwargs)


@fp2.plugins.hookimpl
def fp2_register_backends(register) -> None:  # type: ignore[no-untyped-def]
    register(
        BackendSpec(
            name="oracle",
            factory=_create,
            description=(
                "PRIVILEGED (sim diagnostics only): chunks of the world's camera-only plan — the upper bound "
                "of task-level motion; frozen image + plan-progress tokens"
            ),
        )
    )

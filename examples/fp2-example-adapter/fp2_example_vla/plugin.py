"""Registers the example_vla backend with FP2 (entry point ``example_vla`` in group ``fp2``)."""

from __future__ import annotations

from fp2.plugins import BackendSpec, hookimpl


def _create(checkpoint: str | None = None, tiny: bool = False, **overrides: object) -> object:
    # Imported here, when a backend is built: listing plugins must not import torch.
    from fp2_example_vla.backend import ExampleVlaBackend

    return ExampleVlaBackend.create(checkpoint=checkpoint, tiny=tiny, **overrides)


@hookimpl
def fp2_register_backends(register):
    register(
        BackendSpec(
            name="example_vla",
            factory=_create,
            description="ExampleVla (third-party plugin made with `fp2 new-adapter`)",
        )
    )

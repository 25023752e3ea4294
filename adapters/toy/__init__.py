"""The toy RFM backend: a small, CPU-trainable VLA used by the tests and the quick start.

``ToyBackend.create(tiny=True)`` builds a random model offline in milliseconds;
``ToyBackend.create(checkpoint=DIR)`` loads one saved by :meth:`ToyBackend.save`.
"""

from __future__ import annotations

from fp2.lazy import lazy_exports

# Resolved on first use: importing the package (as the plugin loader does) stays free of torch.
__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "CHECKPOINT_TYPE": "fp2_adapters.toy.backend",
        "BatchError": "fp2_adapters.toy.backend",
        "ToyBackend": "fp2_adapters.toy.backend",
        "apply_lora": "fp2_adapters.toy.backend",
        "ToyRFMConfig": "fp2_adapters.toy.config",
        "tiny_config": "fp2_adapters.toy.config",
        "ToyVLA": "fp2_adapters.toy.model",
        "ToyVLAOutput": "fp2_adapters.toy.model",
        "HashedWordTokenizer": "fp2_adapters.toy.tokenizer",
    },
)

__all__ = [
    "CHECKPOINT_TYPE",
    "BatchError",
    "HashedWordTokenizer",
    "ToyBackend",
    "ToyRFMConfig",
    "ToyVLA",
    "ToyVLAOutput",
    "apply_lora",
    "tiny_config",
]

"""The GR00T N1.7 backend: lerobot 0.6.1's ``GrootPolicy`` behind FP2's backend contract.

``GrootBackend.create(tiny=True)`` builds a tiny random GR00T N1.7 offline (real architecture, ~0.5 M
parameters, a local byte tokenizer); ``GrootBackend.create(checkpoint=DIR)`` loads one saved by
:meth:`GrootBackend.save` (lerobot layout + FP2 sidecars), never touching the hub. lerobot is imported only
when a backend is built. :mod:`~fp2_adapters.groot.tcp_codec` and :mod:`~fp2_adapters.groot.byte_tokenizer`
are shared with the other lerobot-policy backends (batches are checked by :mod:`fp2.batch`).
"""

from __future__ import annotations

from fp2.lazy import lazy_exports

# Resolved on first use: importing the package (as the plugin loader does) stays free of torch.
__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "BatchError": "fp2.batch",
        "GrootBackendConfig": "fp2_adapters.groot.config",
        "tiny_backend_config": "fp2_adapters.groot.config",
        "tiny_model_configs": "fp2_adapters.groot.config",
        "TcpDeltaCodec": "fp2_adapters.groot.tcp_codec",
    },
)

__all__ = ["BatchError", "GrootBackendConfig", "TcpDeltaCodec", "tiny_backend_config", "tiny_model_configs"]

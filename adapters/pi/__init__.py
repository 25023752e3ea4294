"""π0 and π0.5 backends: lerobot 0.6.1's real ``PI0Policy`` / ``PI05Policy`` behind FP2's backend contract.

``Pi05Backend.create(tiny=True)`` builds a tiny random model offline (tests, ``fp2 inspect --tiny``);
``Pi05Backend.create(checkpoint=DIR, tokenizer_dir=TOK)`` loads a local lerobot policy directory;
``backend.save(DIR)`` writes one. See :mod:`fp2_adapters.pi.backend`.
"""

from __future__ import annotations

from fp2.lazy import lazy_exports

# Resolved on first use: importing the package (as the plugin loader does) stays free of torch.
__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "BatchError": "fp2_adapters.pi.backend",
        "Pi0Backend": "fp2_adapters.pi.backend",
        "Pi05Backend": "fp2_adapters.pi.backend",
        "PiBackend": "fp2_adapters.pi.backend",
        "PiBackendConfig": "fp2_adapters.pi.config",
        "TinyPiArchitecture": "fp2_adapters.pi.config",
    },
)

__all__ = ["BatchError", "Pi0Backend", "Pi05Backend", "PiBackend", "PiBackendConfig", "TinyPiArchitecture"]

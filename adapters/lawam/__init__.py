"""The LaWAM-style world-action backend: frozen visual encoder → latent world model → action expert.

LaWAM's own code is not installable (see ``/work/shared/notes/lerobot-0.6.1.md``), so this package writes the
architecture in the project: a frozen transformers SigLIP/DINOv2 encoder, a Transformer world model that
predicts the future visual latent (subgoal tokens) from the current features, the instruction and learned
latent-action tokens, and an action expert that reads the chunk from the predicted subgoal.
``LawamBackend.create(tiny=True)`` builds it offline in about a second;
``LawamBackend.create(checkpoint=DIR)`` loads a saved one; ``encoder_path=DIR`` uses a pretrained encoder
saved with ``save_pretrained``.
"""

from __future__ import annotations

from fp2.lazy import lazy_exports

# Resolved on first use: importing the package (as the plugin loader does) stays free of torch.
__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "CHECKPOINT_TYPE": "fp2_adapters.lawam.backend",
        "LORA_TARGET_MODULES": "fp2_adapters.lawam.backend",
        "LawamBackend": "fp2_adapters.lawam.backend",
        "LawamConfig": "fp2_adapters.lawam.config",
        "VisualEncoderConfig": "fp2_adapters.lawam.config",
        "tiny_config": "fp2_adapters.lawam.config",
        "LawamModel": "fp2_adapters.lawam.model",
        "LawamOutput": "fp2_adapters.lawam.model",
        "WorldModelOutput": "fp2_adapters.lawam.model",
    },
)

__all__ = [
    "CHECKPOINT_TYPE",
    "LORA_TARGET_MODULES",
    "LawamBackend",
    "LawamConfig",
    "LawamModel",
    "LawamOutput",
    "VisualEncoderConfig",
    "WorldModelOutput",
    "tiny_config",
]

"""π0 / π0.5 at their real sizes with random weights, built offline (for :mod:`fp2.bench.gpu_check`).

lerobot's default ``PI0Config`` / ``PI05Config`` *is* the full model: PaliGemma (``gemma_2b`` language
model + SigLIP So400m/14 at 224², 256 tokens per image), the ``gemma_300m`` action expert, 50-step chunks
and 10 flow-matching steps; π0.5 pads its prompt to 200 tokens. Offline only the PaliGemma tokenizer is
missing: the tiny word-level tokenizer stands in (its ids index the first rows of the real 257 152-row
embedding, and the prompt is still padded to ``tokenizer_max_length``), so every tensor has its real shape.
Three cameras (base + two wrists, π0.5's real setup) and bfloat16 weights — lerobot keeps SigLIP, the
projector and the norms in float32 — as lerobot/openpi run π on a GPU.
"""

from __future__ import annotations

import tempfile

from fp2_adapters.pi.backend import Pi0Backend, Pi05Backend, PiBackend
from fp2_adapters.pi.tiny import build_tiny_tokenizer

FULL_SIZE_CAMERAS = ("base", "left_wrist", "right_wrist")
FULL_SIZE_DTYPE = "bfloat16"
_BACKENDS: dict[str, type[PiBackend]] = {"pi0": Pi0Backend, "pi05": Pi05Backend}


def build_full_size(variant: str, device: str, seed: int = 0) -> PiBackend:
    """A random full-size π0 (``variant="pi0"``) or π0.5 (``"pi05"``) on ``device`` (built there)."""
    if variant not in _BACKENDS:
        raise ValueError(f"build_full_size: variant must be one of {sorted(_BACKENDS)}, got {variant!r}")
    with tempfile.TemporaryDirectory(prefix="fp2-pi-tokenizer-") as tokenizer_dir:
        build_tiny_tokenizer().save_pretrained(tokenizer_dir)
        return _BACKENDS[variant].create(
            tokenizer_dir=tokenizer_dir,
            seed=seed,
            device=device,
            cameras=FULL_SIZE_CAMERAS,
            dtype=FULL_SIZE_DTYPE,
        )

"""The shipped toy foundation: a multi-task toy RFM pre-trained on the four sim tasks (stage 0).

A π0.5 user starts from published base weights; FP2's quick start does the same with this checkpoint, so
``fp2 pipeline --quick`` begins at stage 1. ``scripts/make_toy_foundation.sh`` re-creates it from scratch
(demos with fixed seeds, then ``fp2 pretrain``); its training report, with the held-out chunk errors, is
``foundation/fp2_train.json``. ``FOUNDATION_SHA256`` pins the weights the tests and docs describe.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from fp2.checkpoint import CheckpointError

FOUNDATION_DIR = Path(__file__).resolve().parent / "foundation"
FOUNDATION_SHA256 = "9cb95cd720ab8dfcbe9a0f5e34982f6d5b3e4852b774d7792c4fdafdbf1fcec7"
"""sha256 of ``foundation/model.safetensors`` (printed by ``scripts/make_toy_foundation.sh``)."""


def weights_sha256(directory: Path = FOUNDATION_DIR) -> str:
    return hashlib.sha256((directory / "model.safetensors").read_bytes()).hexdigest()


def foundation_dir() -> Path:
    """The shipped checkpoint's directory, after checking its weights are the pinned ones."""
    if not (FOUNDATION_DIR / "model.safetensors").exists():
        raise CheckpointError(
            f"toy foundation: {FOUNDATION_DIR} has no model.safetensors (re-create it with "
            "`bash scripts/make_toy_foundation.sh`)"
        )
    digest = weights_sha256()
    if digest != FOUNDATION_SHA256:
        raise CheckpointError(
            f"toy foundation: {FOUNDATION_DIR}/model.safetensors has sha256 {digest[:12]}…, expected "
            f"{FOUNDATION_SHA256[:12]}… (update FOUNDATION_SHA256 after re-creating it)"
        )
    return FOUNDATION_DIR

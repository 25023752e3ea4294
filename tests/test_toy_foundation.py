"""The shipped toy foundation (adapters/toy/foundation): it loads, with its documented config and weights."""

from __future__ import annotations

import json

import torch

from fp2.plugins import get_plugin_manager
from fp2_adapters.toy.foundation import FOUNDATION_DIR, FOUNDATION_SHA256, foundation_dir, weights_sha256

TASKS = {"insert_peg", "insert_ev_charger", "flip_box", "wipe_curve"}


def test_foundation_weights_match_the_pinned_hash_and_stay_small() -> None:
    assert foundation_dir() == FOUNDATION_DIR and weights_sha256() == FOUNDATION_SHA256
    total = sum(p.stat().st_size for p in FOUNDATION_DIR.rglob("*") if p.is_file())
    assert total <= 20 * 1024 * 1024, f"shipped foundation is {total / 2**20:.1f} MiB (limit 20)"


def test_foundation_loads_through_the_toy_entry_point_with_its_config() -> None:
    backend = get_plugin_manager().backend("toy").factory(checkpoint=str(foundation_dir()))
    cfg = backend.config
    assert (cfg.image_encoder, cfg.image_size, cfg.cameras) == ("keypoints", 64, ("global", "wrist"))
    assert cfg.chunk_length == 16 and abs(cfg.action_period_s - 1 / 15) < 1e-9 and not cfg.wrench_token
    out = backend.infer(backend.make_fake_batch(2, seed=1))
    assert out.actions.shape == (2, 16, 8) and out.tokens.shape == (2, cfg.num_tokens, cfg.d_model)
    assert torch.isfinite(out.actions).all()


def test_foundation_training_report_covers_the_four_tasks_with_held_out_errors() -> None:
    report = json.loads((FOUNDATION_DIR / "fp2_train.json").read_text())
    assert report["stage"] == "pretrain" and report["result"]["steps"] >= 1000
    assert {t for t in TASKS if any(t in d for d in report["datasets"])} == TASKS
    held = report["held_out"]
    assert held["samples"] > 0 and held["step_1"]["pos_mm_median"] < held["step_H"]["pos_mm_p90"]

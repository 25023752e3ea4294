"""A policy saved with lerobot's own ``save_pretrained`` (no ``fp2/`` folder, no ``fp2_backend.json``) is a
backend checkpoint: it loads through FP2's plugin factory, gives the same chunk and tokens as the policy
that was saved, and tells stage 1 that its action statistics still have to be fitted."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import torch

from fp2.plugins import get_plugin_manager


def _save_with_lerobot(name: str, backend: Any, root: Path) -> tuple[Path, dict[str, Any]]:
    """``policy.save_pretrained`` as ``lerobot-train`` does, plus what lerobot itself needs beside it (the
    tokenizer π reads, the Wan2.2 directory the world models name); returns the load overrides."""
    ckpt, overrides = root / "ckpt", {"noise_seed": 0}
    if name == "lingbot_va":
        from fp2_adapters.lerobot_wm.wan_frozen import lingbot_parts, save_parts

        backend.policy._ensure_frozen_modules()
        save_parts(lingbot_parts(backend.policy._frozen), root / "wan")
        backend.policy.config.wan_pretrained_path = str(root / "wan")
    elif name == "fastwam":
        from fp2_adapters.lerobot_wm.wan_frozen import save_parts

        save_parts(backend.parts, root / "wan")
        backend.policy.config.model_id = str(root / "wan")
    backend.policy.save_pretrained(ckpt)
    if name in ("pi0", "pi05"):
        from fp2_adapters.pi.config import TinyPiArchitecture

        backend.tokenizer.save_pretrained(str(ckpt / "tokenizer"))
        overrides["architecture"] = TinyPiArchitecture()  # lerobot's config cannot name the tiny sizes
    return ckpt, overrides


@pytest.mark.parametrize("name", ["pi0", "pi05", "lingbot_va", "fastwam"])
def test_a_lerobot_saved_policy_loads_as_a_backend_with_the_same_chunk(name: str, tmp_path: Path) -> None:
    factory = get_plugin_manager().backend(name).factory
    backend = factory(tiny=True, noise_seed=0)
    batch = backend.make_fake_batch(1)
    expected = backend.infer(batch)
    ckpt, overrides = _save_with_lerobot(name, backend, tmp_path)
    assert not (ckpt / "fp2").exists() and not (ckpt / "fp2_backend.json").exists()
    loaded = factory(checkpoint=str(ckpt), **overrides)
    out = loaded.infer(batch)
    assert torch.equal(out.actions, expected.actions) and torch.equal(out.tokens, expected.tokens)
    assert loaded.needs_normalization  # stage 1 fits FP2's action statistics on the demos
    train = loaded.make_fake_batch(4, with_actions=True)
    loaded.fit_normalization(train["observation.state"], train["action"], train["action_is_pad"])
    assert not loaded.needs_normalization


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from fp2_plugins.mujoco.demos import record_demos

    root = tmp_path_factory.mktemp("lerobot_base") / "demos"
    record_demos("insert_peg", 2, root, seed=0, image_size=32)
    return root


def test_stage1_on_a_lerobot_saved_base_keeps_the_statistics_it_fitted(demos: Path, tmp_path: Path) -> None:
    from fp2.bench.timing import single_thread
    from fp2.training.loop import TrainConfig
    from fp2.training.rfm_stages import AdaptConfig, adapt_backend, load_adapted_backend

    backend = get_plugin_manager().backend("fastwam").factory(tiny=True, noise_seed=0)
    ckpt, _ = _save_with_lerobot("fastwam", backend, tmp_path)
    with single_thread():
        adapt_backend("fastwam", ckpt, [demos], tmp_path / "s1", show_progress=False,
                      config=AdaptConfig(lora_rank=2, train=TrainConfig(steps=2, batch_size=2)))  # fmt: skip
    adapted = load_adapted_backend(tmp_path / "s1")  # what stages 2-3 load
    assert not adapted.needs_normalization  # fitted on the demos, and saved with the adapter
    assert not torch.equal(adapted.codec.delta_std, backend.codec.delta_std)
    assert type(adapted.module).__name__ == "PeftModel"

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
    elif name == "groot":
        _write_groot_base(backend, root)
        backend.policy.config.base_model_path = str(root / "base")
        overrides["max_instruction_tokens"] = 16  # FP2's prompt length, not in lerobot's config
    backend.policy.save_pretrained(ckpt)
    if name in ("pi0", "pi05"):
        from fp2_adapters.pi.config import TinyPiArchitecture

        backend.tokenizer.save_pretrained(str(ckpt / "tokenizer"))
        overrides["architecture"] = TinyPiArchitecture()  # lerobot's config cannot name the tiny sizes
    return ckpt, overrides


def _write_groot_base(backend: Any, root: Path) -> None:
    """What a lerobot GR00T checkpoint points at for its architecture: the base model's config
    (``base_model_path``, a ``GR00TN17Config``) naming its backbone directory (Qwen3-VL config + tokenizer),
    each written with lerobot's / transformers' own ``save_pretrained``."""
    from lerobot.policies.groot.groot_n1_7 import GR00TN17Config
    from transformers import Qwen3VLConfig

    Qwen3VLConfig(**backend.backbone_config).save_pretrained(root / "backbone")
    backend.tokenizer.save_pretrained(str(root / "backbone"))
    config = GR00TN17Config(**{**backend.model_config, "model_name": str(root / "backbone")})
    config.save_pretrained(root / "base")


@pytest.mark.parametrize("name", ["pi0", "pi05", "groot", "lingbot_va", "fastwam"])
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


def test_a_lerobot_saved_groot_names_the_missing_architecture(tmp_path: Path) -> None:
    """lerobot's GR00T save holds no architecture (head counts, M-RoPE sections and deepstack layers are not
    in the tensor shapes): it comes from ``base_model_path``; one FP2 cannot read is a one-line error."""
    from fp2.checkpoint import CheckpointError
    from fp2_adapters.groot.lerobot_saved import lerobot_architecture

    factory = get_plugin_manager().backend("groot").factory
    backend = factory(tiny=True)
    backend.policy.config.base_model_path = "someone/groot-n1.7-finetune"  # a hub id, not downloaded
    backend.policy.save_pretrained(tmp_path / "ckpt")
    with pytest.raises(CheckpointError, match=r"base_model_path 'someone/groot-n1\.7-finetune'") as e:
        factory(checkpoint=str(tmp_path / "ckpt"))
    assert "\n" not in str(e.value)
    # lerobot's default base: its N1.7 config (lerobot's defaults mirror it), the Cosmos-Reason2 backbone.
    backend.policy.config.base_model_path = "nvidia/GR00T-N1.7-3B"
    model, backbone = lerobot_architecture(tmp_path, backend.policy.config)
    assert model["backbone_embedding_dim"] == 2048 and model["select_layer"] == 16
    assert backbone["text_config"]["hidden_size"] == 2048 and model["max_action_dim"] == 16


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

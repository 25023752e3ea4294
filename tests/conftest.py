"""Shared test fixtures: deterministic torch, a fresh plugin manager per test, fake installed plugins."""

from __future__ import annotations

import sys
import textwrap
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from fp2.plugins import reset_plugin_manager


@pytest.fixture(autouse=True)
def _fresh_plugin_manager() -> Iterator[None]:
    reset_plugin_manager()
    yield
    reset_plugin_manager()


@pytest.fixture
def install_fake_plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Callable[..., str]:
    """Make a fake installed distribution (a ``.dist-info`` with an ``fp2`` entry point) on sys.path.

    This exercises the same importlib.metadata path as a ``pip install``-ed third-party plugin.
    """

    monkeypatch.syspath_prepend(str(tmp_path))

    def install(dist: str, entry_name: str, module_source: str) -> str:
        module = f"fake_{dist.replace('-', '_')}_{entry_name}"
        (tmp_path / f"{module}.py").write_text(textwrap.dedent(module_source))
        info = tmp_path / f"{dist.replace('-', '_')}-0.1.dist-info"
        info.mkdir(exist_ok=True)
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
        with (info / "entry_points.txt").open("a") as f:
            f.write(f"[fp2]\n{entry_name} = {module}\n")
        sys.modules.pop(module, None)
        return module

    return install


@pytest.fixture(scope="session")
def tiny_peg_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run directory for insert_peg in seconds: 2 demos (16 px cameras), the toy backend at tiny size
    and a few optimiser steps per stage, with its run.json (``fp2 eval --run`` reads it)."""
    import json

    from fp2.bench.timing import single_thread
    from fp2.evaluation.run_layout import RUN_FILE
    from fp2.training.compressor_stage import CompressorStageConfig, train_compressor_stage
    from fp2.training.force_policy_stage import ForcePolicyStageConfig, train_force_policy_stage
    from fp2.training.loop import TrainConfig
    from fp2.training.rfm_stages import AdaptConfig, adapt_backend
    from fp2_plugins.mujoco.demos import record_demos

    run = tmp_path_factory.mktemp("tiny_peg") / "run"
    record_demos("insert_peg", 2, run / "demos", seed=0, image_size=16)
    few = TrainConfig(steps=3, batch_size=4)
    with single_thread():
        adapt_cfg = AdaptConfig(lora_rank=2, train=few)
        adapt_backend(
            "toy", None, [run / "demos"], run / "s1", config=adapt_cfg, tiny=True, show_progress=False
        )
        train_compressor_stage(
            run / "s1",
            [run / "demos"],
            run / "s2",
            show_progress=False,
            config=CompressorStageConfig(latent_dim=16, num_heads=2, decoder_dim=16, train=few),
        )
        train_force_policy_stage(
            run / "s2",
            [run / "demos"],
            run / "s3",
            show_progress=False,
            config=ForcePolicyStageConfig(history_steps=10, train=few),
        )
    layout = {"task": "insert_peg", "demos": {"insert_peg": "demos"}, "adapted": "s1", "compressor": "s2",
              "force_policies": {"fp2": "s3"}}  # fmt: skip
    (run / RUN_FILE).write_text(json.dumps(layout))
    return run

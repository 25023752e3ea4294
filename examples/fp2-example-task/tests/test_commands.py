"""press_table through the `fp2` commands that take `--task`, as a user runs them: demos → labels →
sim-check → the training stages → eval (tiny steps), each through the installed entry point."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

FP2 = str(Path(sys.executable).with_name("fp2"))  # the console script of this venv


def fp2(*args: str | Path, check: bool = True) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    res = subprocess.run([FP2, *map(str, args)], capture_output=True, text=True, env=env, timeout=600)
    if check and res.returncode != 0:
        raise AssertionError(f"fp2 {' '.join(map(str, args))} exited {res.returncode}:\n{res.stderr[-3000:]}")
    return res


def last_json(res: subprocess.CompletedProcess[str]) -> dict:
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("press") / "demos"
    result = last_json(fp2("demos", "--task", "press_table", "--episodes", "2", "--out", root))
    assert result["episodes"] == 2 and result["task"] == "press_table"
    return root


def test_demos_record_the_plugin_task_and_its_instruction(demos: Path) -> None:
    from fp2.datasets import dataset_task, load_episode_arrays

    assert dataset_task(demos) == "press_table"  # what labels and stage 3 pick the preset from
    episodes = load_episode_arrays(demos, keys=("observation.wrench",))
    assert len(episodes) == 2 and {ep.task for ep in episodes} == {"press the table"}
    # The expert pressed: its demos reach the 10 N target (band ± 2 N).
    assert all(ep["observation.wrench"][:, 2].max() > 8.0 for ep in episodes)


def test_labels_use_the_plugin_preset(demos: Path) -> None:
    from fp2.config import ConfigError
    from fp2.labels import label_config_for, load_labels

    out = last_json(fp2("labels", "--dataset", demos, "--json"))
    assert Path(out["labels"]).is_dir()
    preset = label_config_for("press_table")  # the plugin's k=v overrides of LabelConfig
    assert preset.force_threshold_n == 1.5 and preset.anchoring_mask == (0, 0, 1, 0, 0, 0)
    with pytest.raises(ConfigError, match="press_table"):  # the known presets include the plugin's
        label_config_for("no_such_task")
    written = load_labels(demos)
    assert written.config == preset
    masks = [labels.mask for labels in written.episodes.values()]
    assert all((m[:, [0, 1, 3, 4, 5]] == 0).all() for m in masks)  # z only, as the preset says
    scored = last_json(fp2("labels", "--task", "press_table", "--episodes", "2", "--json"))
    # 1.00 on seeds 0-2 here; the margin covers CPU-dependent contact timing.
    assert scored["mask_agreement"] >= 0.9


def test_sim_check_runs_the_plugin_expert() -> None:
    result = last_json(fp2("sim-check", "--task", "press_table", "--trials", "2", "--json"))
    assert result["task"] == "press_table" and result["trials"] == 2
    # 2 of 2 both here; the camera-only reference replayed with S = 0 presses ~25 N, far out of the band.
    assert result["expert_success_rate"] >= 0.5
    assert result["replay_success_rate"] == 0.0
    assert result["replay_failure_categories"] == {"excess_force_jam": 2}


def test_unknown_task_is_a_usage_error_listing_the_registered_ones() -> None:
    res = fp2("sim-check", "--task", "press_tabel", "--trials", "1", check=False)
    assert res.returncode == 2
    first = res.stderr.strip().splitlines()[0]
    assert "press_tabel" in first and "press_table" in first and "insert_peg" in first


def test_training_stages_and_eval_on_the_plugin_task(demos: Path, tmp_path: Path) -> None:
    """The pipeline's chain at tiny steps: adapt → ψ → π_F → `fp2 eval --task press_table` with and
    without FP2 (`fp2 pipeline --task press_table --quick` runs the same stages longer)."""
    few = ("--steps", "2", "--batch-size", "2")
    s1, s2, s3 = tmp_path / "s1", tmp_path / "s2", tmp_path / "s3"
    fp2("adapt", "--backend", "toy", "--tiny", "--dataset", demos, "--out", s1, *few)
    fp2("train", "compressor", "--adapted", s1, "--dataset", demos, "--out", s2, *few)
    fp2("train", "force-policy", "--compressor", s2, "--dataset", demos, "--out", s3, *few)
    for flags in ((), ("--no-fp2",)):
        out = tmp_path / f"eval{len(flags)}"
        args = ("--task", "press_table", "--force-policy", s3, "--demos", demos, "--trials", "1")
        summary = last_json(fp2("eval", *args, "--workers", "1", "--set", "episode_steps=30", "--out", out,
                                "--json", *flags))  # fmt: skip
        assert summary["task"] == "press_table" and summary["trials"] == 1
        # 30 steps (0.6 s) end before the 1 s hold: a failure the task itself categorised.
        assert sum(summary["failures"].values()) == 1
        assert "press_table" in (out / "summary.md").read_text()

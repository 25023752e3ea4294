"""Bad inputs and faults through the real ``fp2`` CLI (a subprocess each): every case exits with one
``fp2 <command>: error: ...`` line naming the input, no traceback, and leaves every file that existed
before byte-identical. Tiny sizes throughout (2-episode datasets, 2 optimiser steps, a 16-px toy RFM)."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fp2.datasets import DemoWriter, demo_features
from fp2.output_dir import MARKER, command_output

TINY_TOY = ("image_size=16", "patch_size=4", "d_model=16", "num_layers=1", "num_heads=2", "chunk_length=4")
TINY_PSI = ("latent_dim=8", "num_heads=2", "decoder_dim=8", "rfm_stride=10")
FAST = ("--steps", "2", "--batch-size", "4")
# The plugin-command hook imports every plugin (seconds per call); none of these commands needs it.
PROGRESS = re.compile(r"\d+/\d+ \[")  # a tqdm progress bar line (eval's bar over trials)
ENV = {**os.environ, "FP2_NO_PLUGIN_COMMANDS": "1", "FP2_DEBUG": ""}


def fp2(
    *args: str | Path, env: dict[str, str] | None = None, timeout: float = 300
) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "fp2.cli.app", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env or ENV)


def fp2_here(*args: str | Path) -> subprocess.CompletedProcess:
    """The same entry point in this process: for rows whose subprocess would spend tens of seconds
    importing lerobot on a loaded 2-core machine (this process has it imported already)."""
    from fp2.cli.app import main

    out, err = io.StringIO(), io.StringIO()
    saved = os.environ.get("FP2_NO_PLUGIN_COMMANDS")
    os.environ["FP2_NO_PLUGIN_COMMANDS"] = "1"
    try:
        with (
            contextlib.redirect_stdout(out),
            contextlib.redirect_stderr(err),
            pytest.raises(SystemExit) as end,
        ):
            main([str(a) for a in args])
    finally:
        if saved is None:
            os.environ.pop("FP2_NO_PLUGIN_COMMANDS")
        else:
            os.environ["FP2_NO_PLUGIN_COMMANDS"] = saved
    return subprocess.CompletedProcess(args, int(end.value.code or 0), out.getvalue(), err.getvalue())


def ok(*args: str | Path) -> dict:
    res = fp2(*args)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def snapshot(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def refused(res: subprocess.CompletedProcess, *names: str, code: int = 1) -> str:
    """The one-line error (plus at most a hint line), naming each of ``names``; no traceback."""
    lines = [line for line in res.stderr.splitlines() if line.strip() and not PROGRESS.search(line)]
    assert res.returncode == code, res.stderr[-3000:]
    assert "Traceback" not in res.stderr, res.stderr[-3000:]
    assert lines and ": error: " in lines[0] and lines[0].startswith("fp2"), res.stderr
    assert len(lines) <= 2, res.stderr
    for name in names:
        assert name in lines[0], (name, lines[0])
    return lines[0]


def make_demos(root: Path, seed: int, instruction: str = "press and slide") -> Path:
    """Two 40-frame episodes of a press: descend, touch at a random height, press to 10 N."""
    features = demo_features(("global", "wrist"), (16, 16), with_twist=False, with_expert_labels=False)
    rng = np.random.default_rng(seed)
    with DemoWriter(root, features=features, fps=50) as writer:
        for _ in range(2):
            h, n = rng.uniform(0.0, 0.02), 40
            z = np.maximum(h + 0.03 - 0.002 * np.arange(n), h)
            fz = np.where(z <= h + 1e-9, 10.0, 0.0)
            pose = np.column_stack(
                [np.full(n, 0.4), np.zeros(n), z, np.tile([0, 1, 0, 0], (n, 1)), np.ones(n)]
            )
            image = np.full((16, 16, 3), rng.integers(20, 220), np.uint8)
            for t in range(n):
                writer.add_frame(
                    {
                        "observation.images.global": image,
                        "observation.images.wrist": image,
                        "observation.state": pose[t],
                        "observation.wrench": np.array([0, 0, fz[t], 0, 0, 0]),
                        "action": pose[min(t + 1, n - 1)],
                        "task": instruction,
                    }
                )
            writer.save_episode()
    return root


def _tiny_stages(root: Path) -> None:
    """Stages 0–3 on demos A, in this process (one import of torch/lerobot for all), each inside the
    same :func:`command_output` as its CLI command, so the outputs carry the command's marker."""
    from fp2.bench.timing import single_thread
    from fp2.config import parse_override_value
    from fp2.training.compressor_stage import CompressorStageConfig, train_compressor_stage
    from fp2.training.force_policy_stage import ForcePolicyStageConfig, train_force_policy_stage
    from fp2.training.loop import TrainConfig
    from fp2.training.rfm_stages import AdaptConfig, adapt_backend, pretrain_toy

    train = TrainConfig(steps=2, batch_size=4)
    toy = {k: parse_override_value(v) for k, _, v in (kv.partition("=") for kv in TINY_TOY)}
    psi = {k: parse_override_value(v) for k, _, v in (kv.partition("=") for kv in TINY_PSI)}
    demos = [root / "A"]
    with single_thread():
        with command_output(root / "s0", "fp2 pretrain"):
            pretrain_toy(demos, root / "s0", config=train, toy_overrides=toy, show_progress=False)
        with command_output(root / "s1", "fp2 adapt"):
            adapt_backend(
                "toy", root / "s0", demos, root / "s1", config=AdaptConfig(lora_rank=2, train=train)
            )
        with command_output(root / "s2", "fp2 train compressor"):
            cfg = CompressorStageConfig(**psi, train=train)
            train_compressor_stage(root / "s1", demos, root / "s2", config=cfg, show_progress=False)
        with command_output(root / "s3", "fp2 train force-policy"):
            cfg = ForcePolicyStageConfig(history_steps=4, train=train)
            train_force_policy_stage(root / "s2", demos, root / "s3", config=cfg, show_progress=False)


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Demos A and B, and stages 0–3 on A."""
    root = tmp_path_factory.mktemp("cli")
    make_demos(root / "A", seed=0)
    make_demos(root / "B", seed=1, instruction="another task")
    _tiny_stages(root)
    return root


def stage3(work: Path, out: Path, *extra: str, dataset: Path | None = None) -> subprocess.CompletedProcess:
    args = ["--compressor", work / "s2", "--dataset", dataset or work / "A", "--out", out]
    return fp2("train", "force-policy", *args, "--set", "history_steps=4", *extra)


def test_writing_commands_mark_their_output(work: Path) -> None:
    stages = {"s0": "pretrain", "s1": "adapt", "s2": "train compressor", "s3": "train force-policy"}
    for stage, command in stages.items():
        marker = json.loads((work / stage / MARKER).read_text())
        assert marker == {**marker, "command": f"fp2 {command}", "state": "complete"}
        assert not (work / stage / ".resume").exists()


OTHER_FILES = {
    "pretrain": ["pretrain", "--dataset", "{A}", *FAST],
    "adapt": ["adapt", "--backend", "toy", "--base", "{s0}", "--dataset", "{A}", *FAST],
    "force-policy": ["train", "force-policy", "--compressor", "{s2}", "--dataset", "{A}", *FAST],
}


@pytest.mark.parametrize("name", sorted(OTHER_FILES))
def test_out_with_other_files_is_refused(work: Path, tmp_path: Path, name: str) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("not fp2's")
    before = snapshot(work) | snapshot(tmp_path)
    args = [a.format(A=work / "A", s0=work / "s0", s2=work / "s2") for a in OTHER_FILES[name]]
    refused(fp2(*args, "--out", out), str(out), "did not write")
    assert snapshot(work) | snapshot(tmp_path) == before


OTHER_WRITERS = {
    "demos": ["demos", "--task", "insert_peg", "--episodes", "1"],
    "eval": ["eval", "--task", "insert_peg", "--run", "{s1}", "--trials", "1"],
    "pipeline": ["pipeline", "--task", "insert_peg", "--quick"],
}


@pytest.mark.parametrize("name", sorted(OTHER_WRITERS))
def test_other_writers_refuse_a_foreign_directory(work: Path, tmp_path: Path, name: str) -> None:
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "keep.txt").write_text("not fp2's")
    before = snapshot(tmp_path)
    args = [a.format(s1=work / "s1") for a in OTHER_WRITERS[name]]
    refused(fp2(*args, "--out", tmp_path / "mine"), str(tmp_path / "mine"), "did not write")
    assert snapshot(tmp_path) == before


def test_video_refuses_an_existing_file_or_a_directory(tmp_path: Path) -> None:
    (tmp_path / "old.mp4").write_bytes(b"mine")
    before = snapshot(tmp_path)
    refused(fp2("video", "--task", "insert_peg", "--out", tmp_path / "old.mp4"), "old.mp4", "--overwrite")
    refused(fp2("video", "--task", "insert_peg", "--out", tmp_path), str(tmp_path), ".mp4")
    assert snapshot(tmp_path) == before


def test_out_that_is_an_input_or_a_file_is_refused(work: Path, tmp_path: Path) -> None:
    (tmp_path / "file.bin").write_bytes(b"\x00keep")
    before = snapshot(work) | snapshot(tmp_path)
    refused(stage3(work, work / "s2", *FAST), f"--out {work / 's2'}", "is the command's input --compressor")
    refused(stage3(work, work / "s2" / "pif", *FAST), "lies inside", "--compressor")
    refused(stage3(work, tmp_path / "file.bin", *FAST), "file.bin", "is a file")
    assert snapshot(work) | snapshot(tmp_path) == before
    assert not (work / "s2" / "pif").exists()


def test_finished_output_needs_overwrite_and_overwrite_needs_own_output(work: Path, tmp_path: Path) -> None:
    before = snapshot(work)
    refused(stage3(work, work / "s3", *FAST), "finished", "--overwrite")
    refused(stage3(work, work / "s1", *FAST, "--overwrite"), "fp2 adapt")  # another command's output
    assert snapshot(work) == before
    out = tmp_path / "p"
    shutil.copytree(work / "s3", out)
    (out / "model.safetensors").write_bytes(b"stale")
    args = ["--compressor", work / "s2", "--dataset", work / "A", "--out", out, "--set", "history_steps=4"]
    assert fp2_here("train", "force-policy", *args, *FAST, "--overwrite").returncode == 0
    assert json.loads((out / MARKER).read_text())["state"] == "complete"
    assert (out / "model.safetensors").read_bytes() != b"stale"


NEW_S3 = ["train", "force-policy", "--compressor", "{s2}", "--dataset", "{A}", "--out", "{new}"]
BAD_VALUES = {
    "steps0": (["pretrain", "--dataset", "{A}", "--out", "{new}", "--steps", "0"], "--steps", 2),
    "steps-3": (["pretrain", "--dataset", "{A}", "--out", "{new}", "--steps", "-3"], "--steps", 2),
    "batch0": (
        ["adapt", "--backend", "toy", "--dataset", "{A}", "--out", "{new}", "--batch-size", "0"],
        "--batch",
        2,
    ),
    "trials0": (
        ["eval", "--task", "insert_peg", "--run", "{s1}", "--out", "{new}", "--trials", "0"],
        "--trials",
        2,
    ),
    "fraction2": (
        [
            "train",
            "compressor",
            "--backend",
            "toy",
            "--adapted",
            "{s1}",
            "--dataset",
            "{A}",
            "--out",
            "{new}",
            "--set",
            "held_out_fraction=2",
        ],
        "held_out_fraction",
        1,
    ),
    "nested-train": (
        [*NEW_S3, "--set", "train=5"],
        "'train' is a nested config",
        1,
    ),
    "nested-expert": (
        ["sim-check", "--task", "insert_peg", "--set", "expert=5"],
        "'expert' is a nested config",
        1,
    ),
    "backend": (
        ["adapt", "--backend", "nope", "--tiny", "--dataset", "{A}", "--out", "{new}", *FAST],
        "'nope'",
        1,
    ),
    "variant": (
        [*NEW_S3, "--variant", "bogus"],
        "'bogus' is not one of",  # a usage error: the choices are listed by typer
        2,
    ),
}


@pytest.mark.parametrize("name", sorted(BAD_VALUES))
def test_bad_values_are_refused_before_any_work(work: Path, tmp_path: Path, name: str) -> None:
    argv, needle, code = BAD_VALUES[name]
    before = snapshot(work)
    new = tmp_path / "new"
    args = [a.format(A=work / "A", s1=work / "s1", s2=work / "s2", new=new) for a in argv]
    refused(fp2(*args), needle, code=code)
    assert snapshot(work) == before
    assert not new.exists()


def test_an_fp2_error_has_its_traceback_only_when_asked(work: Path) -> None:
    args = ["adapt", "--backend", "nope", "--tiny", "--dataset", work / "A", "--out", work / "x"]
    res = fp2(*args, env={**ENV, "FP2_DEBUG": "1"})
    assert res.returncode == 1 and "Traceback" in res.stderr and "fp2 adapt: error: no backend" in res.stderr
    assert not (work / "x").exists()


def test_stage3_refuses_other_content_at_the_path_stage2_cached(work: Path) -> None:
    """Another task's demos stored where stage 2's demos were: refused, naming both fingerprints."""
    (work / "A").rename(work / "A.orig")
    shutil.copytree(work / "B", work / "A")
    try:
        before = snapshot(work)
        line = refused(stage3(work, work / "p_other", *FAST), f"--dataset {work / 'A'}", "re-run")
        assert line.count("fingerprint") == 2
        assert snapshot(work) == before and not (work / "p_other").exists()
    finally:
        shutil.rmtree(work / "A")
        (work / "A.orig").rename(work / "A")


def test_stage2_rebuilds_a_token_cache_of_other_inputs(work: Path, tmp_path: Path) -> None:
    out = tmp_path / "s2b"
    shutil.copytree(work / "s2", out)
    marker = json.loads((out / MARKER).read_text())
    (out / MARKER).write_text(json.dumps({**marker, "state": "running"}))  # killed after caching
    psi = [a for kv in TINY_PSI for a in ("--set", kv)]
    args = ["--backend", "toy", "--adapted", work / "s1", "--dataset", work / "B", "--out", out, *FAST, *psi]
    assert fp2_here("train", "compressor", *args).returncode == 0
    index = json.loads((out / "token_cache" / "index.json").read_text())
    assert index["datasets"] == [str((work / "B").resolve())]
    assert (
        index["sources"]["datasets"]
        != json.loads((work / "s2" / "report.json").read_text())["sources"]["datasets"]
    )


@pytest.fixture(scope="module")
def interrupted(work: Path) -> Path:
    """A stage-3 run (4 steps, resume state every step) that died after training, before its artefact."""
    from dataclasses import replace

    from fp2.bench.timing import single_thread
    from fp2.training import force_policy_stage as stage

    out = work / "p_killed"
    train = replace(stage.ForcePolicyStageConfig().train, steps=4, batch_size=4, checkpoint_every=1)
    cfg = stage.ForcePolicyStageConfig(history_steps=4, train=train)
    original = stage.evaluate_force_policy
    stage.evaluate_force_policy = lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt())
    try:
        with single_thread(), pytest.raises(KeyboardInterrupt), command_output(out, "fp2 train force-policy"):
            stage.train_force_policy_stage(
                work / "s2", [work / "A"], out, config=replace(cfg), show_progress=False
            )
    finally:
        stage.evaluate_force_policy = original
    assert (out / ".resume" / "state.json").is_file()
    return out


def test_resume_with_other_steps_or_variant_is_refused(work: Path, interrupted: Path) -> None:
    before = snapshot(work)
    line = refused(stage3(work, interrupted, "--steps", "2", "--batch-size", "4"), "steps 4 → 2")
    assert "--overwrite to start over" in line
    args = ["--compressor", work / "s2", "--dataset", work / "A", "--out", interrupted]
    res = fp2_here(
        "train", "force-policy", *args, "--set", "history_steps=4", *FAST[:1], "4", "--variant", "wp_only"
    )
    refused(res, "variant 'fp2' → 'wp_only'")
    assert snapshot(work) == before


def test_stale_temporaries_are_removed_by_the_next_run(work: Path, tmp_path: Path) -> None:
    """A killed run's temporaries go; a killed swap's previous output (``.p.old-<pid>``) comes back."""
    gone = 2**22 + 7  # above any pid_max: no such process
    leftovers = [tmp_path / f".p.writing-{gone}", tmp_path / f".p.tmp-{gone}"]
    for d in [*leftovers, tmp_path / f".p.old-{gone}"]:
        d.mkdir()
    (tmp_path / f".p.old-{gone}" / MARKER).write_text(
        json.dumps({"command": "fp2 train force-policy", "state": "complete"})
    )
    refused(stage3(work, tmp_path / "p", "--steps", "0"), "--steps", code=2)  # usage error: nothing touched
    assert all(d.exists() for d in leftovers)
    refused(stage3(work, tmp_path / "p", *FAST), "finished `fp2 train force-policy` output")
    assert not any(d.exists() for d in leftovers)
    assert (tmp_path / "p" / MARKER).is_file() and not (tmp_path / f".p.old-{gone}").exists()


def test_eval_without_run_json_fails_at_once(work: Path, tmp_path: Path) -> None:
    before = snapshot(work)
    res = fp2("eval", "--task", "insert_peg", "--run", work / "s1", "--out", tmp_path / "e", timeout=120)
    refused(res, f"--run {work / 's1'}", "run.json")
    assert snapshot(work) == before and not (tmp_path / "e").exists()


def test_eval_worker_start_up_error_ends_the_run(work: Path, tmp_path: Path) -> None:
    """Workers that cannot load the stack: the run ends with their error (it used to respawn them forever)."""
    adapted = tmp_path / "s1_broken"
    shutil.copytree(work / "s1", adapted)
    (adapted / "adapter" / "adapter_config.json").unlink()
    run = tmp_path / "run"
    run.mkdir()
    policies = {"fp2": str(work / "s3")}
    info = {"adapted": str(adapted), "compressor": str(work / "s2"), "force_policies": policies}
    info["demos"] = {"insert_peg": str(work / "A")}
    (run / "run.json").write_text(json.dumps(info))
    before = snapshot(tmp_path)
    args = ["--task", "insert_peg", "--run", run, "--no-fp2", "--trials", "2", "--workers", "2"]
    res = fp2("eval", *args, "--out", run / "eval", timeout=240)
    refused(res, "adapter_config.json")
    assert snapshot(tmp_path) == before and not (run / "eval").exists()


def _broken_dataset(work: Path, tmp_path: Path, how: str) -> Path:
    import pyarrow.parquet as pq

    root = tmp_path / how
    shutil.copytree(work / "A", root)
    data = sorted((root / "data").rglob("*.parquet"))[0]
    if how == "no_wrench":
        pq.write_table(pq.read_table(data).drop(["observation.wrench"]), data)
    elif how == "bad_info":
        (root / "meta" / "info.json").write_text((root / "meta" / "info.json").read_text()[:-20])
    elif how == "truncated":
        data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    return root


@pytest.mark.parametrize(
    ("how", "needle"),
    [
        ("no_wrench", "declares ['observation.wrench'] but the data files"),
        ("bad_info", "meta/info.json is not valid JSON"),
        ("truncated", "cannot be read: ArrowInvalid"),
    ],
)
def test_broken_datasets_are_named(work: Path, tmp_path: Path, how: str, needle: str) -> None:
    root = _broken_dataset(work, tmp_path, how)
    before = snapshot(tmp_path)
    res = fp2_here("pretrain", "--dataset", root, "--out", tmp_path / "out", *FAST)
    refused(res, f"dataset {root}", needle)
    assert snapshot(tmp_path) == before and not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        ({"format_version": "1"}, "format_version is the string '1'; expected the integer 1"),
        ({"extra_key": 1}, "unknown key(s) ['extra_key']"),
    ],
)
def test_checkpoint_header_problems_are_named(work: Path, tmp_path: Path, edit: dict, needle: str) -> None:
    s2 = tmp_path / "s2"
    shutil.copytree(work / "s2", s2)
    header = json.loads((s2 / "compressor" / "config.json").read_text())
    (s2 / "compressor" / "config.json").write_text(json.dumps({**header, **edit}))
    before = snapshot(tmp_path)
    args = ["--compressor", s2, "--dataset", work / "A", "--out", tmp_path / "p", "--set", "history_steps=4"]
    refused(fp2("train", "force-policy", *args, *FAST), f"checkpoint {s2 / 'compressor'}", needle)
    assert snapshot(tmp_path) == before


def _fake_plugin(root: Path, source: str) -> dict[str, str]:
    """An installed-looking distribution ``broken-dist`` with entry point ``broken``; the env to see it."""
    (root / "broken_fp2_plugin.py").write_text("import fp2.plugins\n\n" + source)
    info = root / "broken_dist-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-dist\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[fp2]\nbroken = broken_fp2_plugin\n")
    return {**ENV, "PYTHONPATH": str(root)}


def test_a_raising_plugin_hook_is_named_with_its_distribution(tmp_path: Path) -> None:
    hook = "@fp2.plugins.hookimpl\ndef fp2_register_tasks(register):\n    raise RuntimeError('boom')\n"
    res = fp2("plugins", "--json", env=_fake_plugin(tmp_path, hook))
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr
    (broken,) = [b for b in json.loads(res.stdout)["broken"] if b["plugin"] == "broken"]
    assert broken["distribution"] == "broken-dist"
    assert "fp2_register_tasks" in broken["reason"] and "boom" in broken["reason"]


def test_an_unexpected_exception_keeps_its_traceback_and_is_called_a_bug(tmp_path: Path) -> None:
    hook = (
        "@fp2.plugins.hookimpl\ndef fp2_register_commands(app):\n"
        "    @app.command()\n    def crash():\n        return 1 / 0\n"
    )
    env = _fake_plugin(tmp_path, hook)
    env.pop("FP2_NO_PLUGIN_COMMANDS")
    res = fp2("crash", env=env)
    assert res.returncode == 1 and "Traceback" in res.stderr and "ZeroDivisionError" in res.stderr
    assert "fp2 crash: internal error" in res.stderr and "bug" in res.stderr.splitlines()[-1]


def test_labels_out_is_guarded_like_the_other_writers(work: Path, tmp_path: Path) -> None:
    """``fp2 labels --dataset D --out X`` (D + label features, written by lerobot's tools): a foreign
    directory, a file, D itself or a directory inside D is refused with nothing touched; its own finished
    output is replaced only with --overwrite."""
    from fp2.labels.features import has_label_features

    demos = work / "A"
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "keep.txt").write_text("not fp2's")
    (tmp_path / "file.bin").write_bytes(b"\x00keep")
    before, before_work = snapshot(work) | snapshot(tmp_path), snapshot(work)
    for out, needles in (
        (tmp_path / "mine", (str(tmp_path / "mine"), "did not write")),
        (tmp_path / "file.bin", ("file.bin", "is a file")),
        (demos, ("is the command's input --dataset",)),
        (demos / "labelled", ("lies inside", "--dataset")),
    ):
        refused(fp2_here("labels", "--dataset", demos, "--out", out), *needles)
    assert snapshot(work) | snapshot(tmp_path) == before
    assert not (demos / "labelled").exists()
    out = tmp_path / "labelled"
    assert fp2_here("labels", "--dataset", demos, "--out", out, "--json").returncode == 0
    assert has_label_features(out) and json.loads((out / MARKER).read_text())["state"] == "complete"
    assert snapshot(work) == before_work  # D untouched
    written = snapshot(out)
    refused(fp2_here("labels", "--dataset", demos, "--out", out), "finished", "--overwrite")
    assert snapshot(out) == written
    assert fp2_here("labels", "--dataset", demos, "--out", out, "--overwrite").returncode == 0
    assert has_label_features(out)


def test_temporaries_of_live_processes_stay(tmp_path: Path) -> None:
    from fp2.atomic_io import remove_stale_temporaries

    live = tmp_path / f".x.tmp-{os.getppid()}"
    live.mkdir()
    remove_stale_temporaries(tmp_path, "x")
    assert live.is_dir()


def test_help_examples_name_real_task_keys() -> None:
    from dataclasses import fields

    from fp2.cli.sim_cmd import SET_HELP
    from fp2_plugins.mujoco.tasks.insert_peg import InsertPegConfig

    key = SET_HELP.split("--set ")[1].split("=")[0]
    assert key in {f.name for f in fields(InsertPegConfig)}


def test_eval_takes_any_run_not_only_a_pipeline_run_json(work: Path, tmp_path: Path) -> None:
    """A run trained by hand: --force-policy alone finds ψ and the adapted RFM from what each stage
    recorded, and a directory that merely holds the stage outputs works as --run."""
    short = ("--task", "insert_peg", "--trials", "1", "--workers", "1", "--set", "episode_steps=10")
    res = fp2_here("eval", *short, "--force-policy", work / "s3", "--out", tmp_path / "fp2", "--json")
    assert res.returncode == 0, res.stderr[-3000:]
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["method"] == "fp2[fp2]" and summary["trials"] == 1
    res = fp2_here("eval", *short, "--run", work, "--no-fp2", "--out", tmp_path / "alone", "--json")
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads(res.stdout.strip().splitlines()[-1])["method"] == "foundation"
    for out in ("fp2", "alone"):
        assert json.loads((tmp_path / out / "metrics.json").read_text())["trials"] == 1


def test_load_run_names_what_is_missing_or_ambiguous(work: Path, tmp_path: Path) -> None:
    from fp2.checkpoint import CheckpointError
    from fp2.evaluation.run_layout import load_run

    run = load_run(work)
    assert Path(run.adapted) == (work / "s1").resolve() and Path(run.compressor) == (work / "s2").resolve()
    assert {k: Path(v) for k, v in run.force_policies.items()} == {"fp2": (work / "s3").resolve()}
    assert run.demos_for("insert_peg") == (str((work / "A").resolve()),)
    twice = tmp_path / "twice"
    for name in ("a", "b"):
        shutil.copytree(work / "s1", twice / name)
    with pytest.raises(CheckpointError, match=r"several adapted outputs .* pass --adapted"):
        load_run(twice)
    with pytest.raises(CheckpointError, match=r"no run\.json and no stage outputs"):
        load_run(tmp_path / "twice" / "a")
    with pytest.raises(CheckpointError, match=r"--compressor .*: expected a stage-2 output"):
        load_run(compressor=work / "s1")
    with pytest.raises(CheckpointError, match="has no trained compressor"):
        load_run(adapted=work / "s1").require_compressor()


def test_attach_fp2_example_rolls_out_both_methods_and_plots(work: Path, tmp_path: Path) -> None:
    """examples/attach_fp2.py on a run trained by hand (its stage-3 output alone), at tiny size."""
    import runpy

    script = Path(__file__).resolve().parents[1] / "examples" / "attach_fp2.py"
    main = runpy.run_path(str(script))["main"]
    args = ["--force-policy", str(work / "s3"), "--task", "insert_peg", "--set", "episode_steps=10"]
    results = main([*args, "--image-size", "16", "--out", str(tmp_path / "attach")])
    assert set(results) == {"foundation", "fp2"}
    assert all(r["steps"] > 0 and r["max_force_n"] >= 0.0 for r in results.values())
    assert (tmp_path / "attach" / "force.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

"""Looking at a rollout: `fp2 eval --view-trials/--rerun` keeps a trial whole (record, mp4, .rrd), and
`fp2 view RECORD` logs it to rerun; a file that is not a record is a usage error."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from fp2.cli.app import main

ENTITIES = {
    "/wrench/force", "/wrench/torque", "/command/selection", "/command/wrench", "/policy/selection",
    "/policy/wrench", "/tcp/position/measured", "/tcp/position/reference", "/world/measured_tcp",
    "/world/reference_tcp", "/world/path/measured", "/world/path/reference", "/world/tcp",
    "/world/tcp/sigma", "/camera/global", "/camera/wrist",
}  # fmt: skip
STEPS = 60  # episode_steps of the test trials: 12 frames at every 5th step


@pytest.fixture(scope="module")
def viewed_eval(tiny_peg_run: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """A 2-trial fp2 eval of the tiny run with trial 1 viewed and logged to rerun."""
    from fp2.evaluation.run_eval import EvalSpec, evaluate

    out = tmp_path_factory.mktemp("view_eval") / "eval"
    spec = EvalSpec("insert_peg", tiny_peg_run, "fp2", image_size=16, overrides=(f"episode_steps={STEPS}",))
    summary = evaluate(spec, 2, 100_000, out, workers=1, view_trials=(1,), rerun=True)
    return out, summary


def _rrd_rows(path: Path) -> dict[str, int]:
    """Entity path → number of time-indexed rows in the .rrd, read back with rerun's own reader."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(path).store().stream():
        if not chunk.is_static:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


def test_eval_keeps_the_viewed_trial_with_its_frames_band_and_outcome(viewed_eval: tuple[Path, dict]) -> None:
    from fp2.evaluation.records import load_trials
    from fp2.evaluation.view_record import load_view_record

    out, summary = viewed_eval
    stem = "view/fp2_fp2__trial1"
    assert summary["views"] == [f"{stem}.npz", f"{stem}.mp4", f"{stem}.rrd"]
    assert sorted(p.name for p in (out / "view").iterdir()) == [
        f"fp2_fp2__trial1.{s}" for s in ("mp4", "npz", "rrd")
    ]
    assert f"- {stem}.mp4" in (out / "summary.md").read_text()
    record = load_view_record(out / f"{stem}.npz")
    trial = load_trials(next(out.glob("trials_*.json")))[1]
    assert len(record.log) == trial.steps == STEPS
    np.testing.assert_array_equal(
        np.nan_to_num(record.log.steps["measured_wrench_tcp"][:, :3]), trial.forces_tcp
    )
    assert record.info["trial"] == 1 and record.info["success"] == trial.success and record.info["fps"] == 10
    n = math.ceil(STEPS / 5)
    np.testing.assert_array_equal(record.frame_steps, np.arange(0, STEPS, 5))
    assert {cam: v.shape for cam, v in record.frames.items()} == {
        c: (n, 16, 16, 3) for c in ("global", "wrist")
    }
    assert record.frames["global"].std() > 0  # rendered pictures, not blank buffers
    assert record.band_n is not None and record.band_n.shape == (200, 2)


def test_eval_mp4_has_one_frame_per_kept_camera_frame(viewed_eval: tuple[Path, dict]) -> None:
    import av

    out, _ = viewed_eval
    with av.open(str(out / "view/fp2_fp2__trial1.mp4")) as container:
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    # 16 px cameras scaled ×8 and stacked (256 px tall); the plot beside them is 1.5 × as wide as tall
    assert len(frames) == math.ceil(STEPS / 5)
    assert frames[0].shape == (256, 128 + 384, 3)
    assert not np.array_equal(frames[0], frames[-1])  # the cursor and the cameras move


def test_eval_rrd_holds_every_step_and_frame(viewed_eval: tuple[Path, dict]) -> None:
    out, _ = viewed_eval
    rows = _rrd_rows(out / "view/fp2_fp2__trial1.rrd")
    assert ENTITIES - {"/world/path/measured", "/world/path/reference"} <= set(rows)
    assert rows["/wrench/force"] == rows["/world/tcp/sigma"] == rows["/command/selection"] == STEPS
    assert rows["/camera/global"] == rows["/camera/wrist"] == math.ceil(STEPS / 5)


def test_fp2_view_writes_an_rrd_of_the_record(
    viewed_eval: tuple[Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, _ = viewed_eval
    rrd = tmp_path / "trial1.rrd"
    with pytest.raises(SystemExit) as done:
        main(["view", str(out / "view/fp2_fp2__trial1.npz"), "--out", str(rrd)])
    assert done.value.code == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["steps"] == STEPS and printed["frames"] == {"global": 12, "wrist": 12}
    rows = _rrd_rows(rrd)
    assert rows["/wrench/force"] == STEPS and rows["/camera/wrist"] == 12
    from rerun.chunk import RrdReader

    static = {c.entity_path for c in RrdReader(rrd).store().stream() if c.is_static}
    assert {"/world/path/measured", "/world/path/reference", "/world/tcp/sigma"} <= static


def test_fp2_view_reads_a_plain_episode_log(
    viewed_eval: tuple[Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """What ``fp2.roll_out(...).save("x.json")`` writes is a record too (no cameras)."""
    from fp2.runtime import EpisodeLog

    out, _ = viewed_eval
    log = EpisodeLog.load(out / "view/fp2_fp2__trial1.npz")
    log.save(tmp_path / "log.json")
    with pytest.raises(SystemExit) as done:
        main(["view", str(tmp_path / "log.json")])
    assert done.value.code == 0 and json.loads(capsys.readouterr().out)["frames"] == {}
    rows = _rrd_rows(tmp_path / "log.rrd")
    assert rows["/wrench/force"] == STEPS and "/camera/global" not in rows


@pytest.mark.parametrize("name, content", [("notes.txt", b"hello"), ("fake.npz", b"not a zip"),
                                           ("missing.npz", None), ("empty.json", b"{}")])  # fmt: skip
def test_fp2_view_rejects_what_is_not_a_record(
    name: str, content: bytes | None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(SystemExit) as done:
        main(["view", str(path)])
    err = capsys.readouterr().err
    assert done.value.code == 2
    assert "Traceback" not in err
    first = err.splitlines()[0]
    assert first.startswith("fp2 view: error: ") and str(path) in first and "episode record" in first
    assert not path.with_suffix(".rrd").exists()


def test_view_trials_outside_the_eval_are_refused_before_any_trial(tiny_peg_run: Path) -> None:
    from fp2.config import ConfigError
    from fp2.evaluation.run_eval import EvalSpec, run_trials

    spec = EvalSpec("insert_peg", tiny_peg_run, "foundation", image_size=16)
    with pytest.raises(ConfigError, match=r"--view-trials: \[2\] not among the trials 0 … 1"):
        run_trials(spec, 2, 0, workers=1, view_trials=(0, 2))


def test_eval_rejects_a_malformed_view_trials_list(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["eval", "--task", "insert_peg", "--force-policy", str(tmp_path), "--out", str(tmp_path / "e")]
    with pytest.raises(SystemExit) as done:
        main([*argv, "--view-trials", "0,x"])
    assert done.value.code == 2
    assert "--view-trials" in capsys.readouterr().err and not (tmp_path / "e").exists()


def test_fp2_view_without_rerun_says_how_to_install_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "rerun", None)  # what `import rerun` finds uninstalled
    (tmp_path / "x.npz").write_bytes(b"")
    with pytest.raises(SystemExit) as done:
        main(["view", str(tmp_path / "x.npz")])
    assert done.value.code == 1
    assert capsys.readouterr().err.strip() == (
        "fp2 view: error: rerun-sdk is not installed; install the viewer with `pip install 'fp2[viz]'`"
    )


def test_fp2_view_spawn_without_a_display_keeps_the_rrd_and_says_so(
    viewed_eval: tuple[Path, dict],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    if not sys.platform.startswith("linux"):
        pytest.skip("the display check is Linux's (DISPLAY / WAYLAND_DISPLAY)")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out, _ = viewed_eval
    rrd = tmp_path / "t.rrd"
    with pytest.raises(SystemExit) as done:
        main(["view", str(out / "view/fp2_fp2__trial1.npz"), "--out", str(rrd), "--spawn"])
    assert done.value.code == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.startswith("fp2 view: error: --spawn: no display here")
    assert _rrd_rows(rrd)["/wrench/force"] == STEPS

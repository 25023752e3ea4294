"""The task regulator beside FP2's runtime: ``fp2 eval --regulator`` (the runtime bound) and
``fp2 corrections`` (a trained stack's own episodes, labelled by the regulator, that stages 2–3 train on
with the demos)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from fp2.cli.app import build_app
from fp2.robots.interface import RobotCommand
from fp2.robots.sim import TaskEnvRobot
from fp2_plugins.mujoco.regulated_robot import RegulatedRobot, RegulatedStep
from fp2_plugins.mujoco.tasks import make_task_env

SHORT = "episode_steps=40"
APP = build_app()


def _last_json(output: str) -> dict:
    """The JSON line a command printed (progress bars share the captured output)."""
    line = next(line for line in reversed(output.splitlines()) if '{"' in line)
    return json.loads(line[line.index('{"') :])


class _SpyRobot(TaskEnvRobot):
    """A TaskEnvRobot that keeps every command it is sent."""

    def __init__(self, env: object) -> None:
        super().__init__(env)
        self.sent: list[RobotCommand] = []

    def send(self, command: RobotCommand) -> None:
        self.sent.append(command)
        super().send(command)


def test_the_regulator_answers_once_per_step_and_never_alters_the_command() -> None:
    env = make_task_env("insert_peg", render_images=False, image_size=16)
    spy = _SpyRobot(env)
    steps: list[RegulatedStep] = []
    robot = RegulatedRobot(spy, on_step=steps.append)
    answers = []
    try:
        state = robot.reset(seed=3)
        down = np.array(state.tcp_pose, dtype=np.float64)
        down[2] -= 0.08  # a reference into the hole's rim: the regulator switches to force mode on contact
        for _ in range(60):
            robot.read_state()
            answers.append(robot.regulator_command())
            robot.send(RobotCommand(pose_ref=down, gripper=1.0))
    finally:
        robot.close()
    assert len(steps) == len(spy.sent) == 60
    assert any(s.regulation.selection.any() for s in steps), "the regulator never selected a force axis"
    for step, sent, answer in zip(steps, spy.sent, answers, strict=True):
        assert sent is step.command and np.array_equal(sent.pose_ref, down) and not np.any(sent.selection)
        assert np.array_equal(answer.selection, step.regulation.selection)
        assert np.array_equal(answer.wrench_des, step.regulation.wrench)


def test_regulator_mode_needs_a_robot_with_a_regulator() -> None:
    from dataclasses import replace

    from fp2.config import ConfigError
    from fp2.runtime import PolicyStack, RuntimeConfig, run_episode
    from fp2_adapters.oracle.backend import OracleBackend

    robot = TaskEnvRobot(make_task_env("insert_peg", render_images=False, image_size=16))
    config = replace(RuntimeConfig(), mode="regulator", clock="sim")
    with pytest.raises(ConfigError, match="regulator_command"):
        run_episode(robot, PolicyStack(OracleBackend.create(tiny=True)), config, duration_s=0.1, seed=0)
    robot.close()


def test_a_task_without_a_regulator_is_refused() -> None:
    class NoRegulator:
        _task = object()
        period_s, law_ticks_per_period = 0.02, 20

    with pytest.raises(TypeError, match="no visible_world"):
        RegulatedRobot(NoRegulator())


def test_eval_regulator_runs_the_rfm_with_the_regulator_in_place_of_pi_f(
    tiny_peg_run: Path, tmp_path: Path
) -> None:
    runner = CliRunner()
    args = ["eval", "--task", "insert_peg", "--run", str(tiny_peg_run), "--trials", "1", "--workers", "1"]
    result = runner.invoke(
        APP, [*args, "--regulator", "--set", SHORT, "--out", str(tmp_path / "e"), "--json"]
    )
    assert result.exit_code == 0, result.output
    summary = _last_json(result.output)
    assert summary["method"] == "regulator" and summary["trials"] == 1
    both = runner.invoke(APP, [*args, "--regulator", "--no-fp2", "--out", str(tmp_path / "x")])
    assert both.exit_code == 2 and "at most one of" in both.output
    assert not (tmp_path / "x").exists()


def test_corrections_record_regulator_labels_that_stages_2_and_3_train_on(
    tiny_peg_run: Path, tmp_path: Path
) -> None:
    from fp2.datasets import load_episode_arrays
    from fp2.labels import load_labels
    from fp2.labels.expert import EXPERT_KEYS
    from fp2.training.compressor_stage import CompressorStageConfig, train_compressor_stage
    from fp2.training.force_policy_stage import ForcePolicyStageConfig, train_force_policy_stage
    from fp2.training.loop import TrainConfig

    out = tmp_path / "corr"
    result = CliRunner().invoke(
        APP,
        ["corrections", "--task", "insert_peg", "--run", str(tiny_peg_run), "--episodes", "2",
         "--image-size", "16", "--set", SHORT, "--out", str(out)],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    info = _last_json(result.output)
    assert (
        info["kind"] == "corrections"
        and info["seeds"] == [50_000, 50_001]
        and info["policy_variant"] == "fp2"
    )
    episodes = load_episode_arrays(out, keys=(*EXPERT_KEYS, "observation.wrench"))
    assert [len(e["observation.wrench"]) for e in episodes] == [40, 40]  # two worker processes, seed order
    episode = episodes[0]
    labels = load_labels(out)
    header = json.loads((out / "fp2_labels" / "labels.json").read_text())
    assert header["source"] == "expert" and header["lead"] is False
    stored = labels[episode.episode_index]
    assert np.array_equal(stored.mask, (episode["expert.mask"] >= 0.5).astype(np.float64))
    # Stages 2 and 3 take the demos and the corrections together, unchanged.
    demos = tiny_peg_run / "demos"
    few = TrainConfig(steps=2, batch_size=4)
    cfg2 = CompressorStageConfig(latent_dim=16, num_heads=2, decoder_dim=16, train=few)
    train_compressor_stage(
        tiny_peg_run / "s1", [demos, out], tmp_path / "s2", config=cfg2, show_progress=False
    )
    report = train_force_policy_stage(
        tmp_path / "s2",
        [demos, out],
        tmp_path / "s3",
        config=ForcePolicyStageConfig(history_steps=10, train=few, held_out_fraction=0.25),
        show_progress=False,
    )
    demo_frames = sum(
        len(e["observation.wrench"]) for e in load_episode_arrays(demos, keys=("observation.wrench",))
    )
    assert report["train_samples"] + report["held_out_samples"] == demo_frames + 80  # 4 episodes, 1 held out


def test_pipeline_runs_a_correction_round_and_scores_the_bound(tmp_path: Path) -> None:
    from fp2.datasets import load_episode_arrays
    from fp2.evaluation.pipeline import PipelineConfig, run_pipeline

    cfg = PipelineConfig(
        "insert_peg",
        backend="oracle",
        demo_episodes=2,
        image_size=16,
        compressor_steps=2,
        policy_steps=2,
        eval_trials=1,
        workers=1,
        correction_rounds=1,  # the default is two; one shows the wiring
        correction_episodes=1,
        evaluate_demos_only=False,  # one eval fewer: the round-0 π_F is scored as "fp2" is
        rollout_overrides=(SHORT,),  # 40-step evaluation and correction episodes: the wiring, not the scores
    )
    out = tmp_path / "run"
    report = run_pipeline(cfg, out, log=lambda message: None)
    assert {"foundation", "fp2", "regulation_bound"} <= set(report) and "fp2_demos_only" not in report
    assert report["corrections"] == [{"round": 1, "episodes": 1, "success_rate": report["corrections"][0][
        "success_rate"], "seeds": [50_000, 50_000]}]  # fmt: skip
    run = json.loads((out / "run.json").read_text())
    assert run["compressor"] == "s2_compressor_r1" and run["force_policies"] == {
        "fp2": "s3_force_policy_r1/fp2"
    }
    stage3 = json.loads((out / "s3_force_policy_r1" / "fp2" / "report.json").read_text())
    assert [Path(p).name for p in stage3["datasets"]] == ["insert_peg", "round1"]
    assert sorted(p.name for p in (out / "eval").iterdir()) == ["foundation", "fp2", "regulator"]
    corrections = load_episode_arrays(out / "corrections" / "round1", keys=("observation.wrench",))
    assert [len(e["observation.wrench"]) for e in corrections] == [40]

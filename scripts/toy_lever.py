"""One row of docs/results.md's toy-foundation lever table: stage 0 on demos, then the foundation alone.

    .venv/bin/python scripts/toy_lever.py --out runs/lever --data runs/toy_foundation/demos/insert_peg \\
        --steps 3000 --oversample 0.004 8 [--set proprio_xy=true] [--trials 10]

Trains the toy RFM (``pretrain_toy``: 10 % of episodes held out, their chunk errors in
``<out>/s0/fp2_train.json``), wraps the checkpoint as a stage-1 output and evaluates the foundation policy
alone (S = 0) on the test worlds ``100000 …``. Prints the held-out errors and the eval summary as JSON.
"""

from __future__ import annotations

import argparse
import functools
import json
import shutil
from pathlib import Path

import fp2.training.rfm_stages as stages
from fp2.evaluation.run_eval import RUN_FILE, EvalSpec, evaluate
from fp2.training.data import oversample_moving_frames
from fp2.training.loop import TrainConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--data", nargs="+", required=True, help="demo datasets; the first is the eval task's")
    ap.add_argument("--task", default="insert_peg")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--oversample", nargs=2, type=float, metavar=("SCALE_M", "MAX_REPEAT"), default=None)
    ap.add_argument("--set", nargs="*", default=[], help="toy config key=value (JSON values)")
    ap.add_argument("--trials", type=int, default=10)
    a = ap.parse_args()
    if a.oversample is not None:
        scale, repeat = a.oversample
        stages.oversample_moving_frames = functools.partial(  # type: ignore[assignment]
            oversample_moving_frames, scale_m=scale, max_repeat=int(repeat)
        )
    toy: dict = {"image_size": 64, "d_model": 64, "num_layers": 2, "num_heads": 4}
    for kv in a.set:
        key, value = kv.split("=", 1)
        try:
            toy[key] = json.loads(value)
        except json.JSONDecodeError:
            toy[key] = value
    s0, s1 = a.out / "s0", a.out / "s1"
    if not (s0 / "model.safetensors").exists():
        cfg = TrainConfig(steps=a.steps, batch_size=32, lr=1e-3, warmup_steps=50)
        stages.pretrain_toy(a.data, s0, config=cfg, toy_overrides=toy, show_progress=False)
    if not s1.exists():
        shutil.copytree(s0, s1 / "weights")
        header = {"type": stages.ADAPTED_TYPE, "backend": "toy", "base": None, "mode": "full",
                  "lora_rank": None, "datasets": a.data, "result": {}}  # fmt: skip
        (s1 / stages.ADAPTED_FILE).write_text(json.dumps(header))
    run = {"task": a.task, "backend": "toy", "demos": {a.task: str(Path(a.data[0]).resolve())},
           "adapted": "s1", "compressor": "none", "force_policies": {}}  # fmt: skip
    (a.out / RUN_FILE).write_text(json.dumps(run))
    held = json.loads((s0 / "fp2_train.json").read_text())["held_out"]
    result: dict = {"held_out": held}
    if a.trials:
        evaluate(EvalSpec(a.task, str(a.out), "foundation", image_size=64), a.trials, 100_000, a.out / "eval")
        methods = json.loads((a.out / "eval" / "metrics.json").read_text())["methods"]
        summary = next(iter(methods.values()))
        result["eval"] = {k: summary[k] for k in ("mean_score", "contact_phase_rate", "failures")}
    print(json.dumps(result))


if __name__ == "__main__":
    main()

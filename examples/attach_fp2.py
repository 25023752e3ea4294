"""Attach FP2 to a trained run and roll out one sim episode, plotting force against the demo band.

    .venv/bin/python examples/attach_fp2.py --run runs/peg --task insert_peg --out runs/attach
    .venv/bin/python examples/attach_fp2.py --force-policy runs/s3 --task insert_peg --out runs/attach

The run is whatever ``fp2 eval`` accepts: a ``fp2 pipeline`` directory, a directory holding the stage
outputs, or the stage-3 output alone (it names its ψ, which names the adapted RFM). The same world is
rolled out twice — the foundation policy alone (S = 0, impedance) and with FP2 (ψ + π_F + the hybrid
law) — and ``<out>/force.png`` shows both force norms over the demos' mean ± std band. Prints one JSON
line per method.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import fp2


def main(argv: list[str] | None = None) -> dict[str, dict[str, object]]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, help="run directory (run.json or stage outputs)")
    parser.add_argument("--force-policy", type=Path, help="stage-3 output (instead of --run)")
    parser.add_argument("--task", default="insert_peg", help="sim task (default: insert_peg)")
    parser.add_argument("--seed", type=int, default=100_000, help="world seed (default: 100000)")
    parser.add_argument("--image-size", type=int, default=64, help="camera resolution (default: 64)")
    parser.add_argument("--set", action="append", default=[], help="task override key=value")
    parser.add_argument("--out", type=Path, required=True, help="directory for force.png")
    args = parser.parse_args(argv)

    run = fp2.load_run(args.run, force_policy=args.force_policy)
    demos = fp2.demo_forces(run, args.task)
    traces: dict[str, np.ndarray] = {}
    results: dict[str, dict[str, object]] = {}
    for method, with_fp2 in (("foundation", False), ("fp2", True)):
        stack = fp2.load_policy_stack(run, task=args.task, with_fp2=with_fp2)
        log = fp2.roll_out(
            args.task, stack, seed=args.seed, method=method, image_size=args.image_size, overrides=args.set
        )
        force = np.nan_to_num(np.asarray(log.steps["measured_wrench_tcp"])[:, :3])  # (T, 3) N, TCP frame
        robot = log.meta.get("robot", {})
        traces[f"{method} ({'ok' if robot.get('success') else 'fail'})"] = force
        results[method] = {
            "success": bool(robot.get("success", False)),
            "score": float(robot.get("score", 0.0)),
            "max_force_n": float(np.linalg.norm(force, axis=1).max(initial=0.0)),
            "steps": len(log),
        }
        print(json.dumps({"method": method, **results[method]}))
    args.out.mkdir(parents=True, exist_ok=True)
    title = f"{args.task}, seed {args.seed}"
    fp2.plot_force_traces(args.out / "force.png", demos, traces, title=title)
    return results


if __name__ == "__main__":
    main()

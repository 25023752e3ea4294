"""Hash three expert episodes of a task, to compare sim outcomes across CPUs or BLAS kernels.

Run it twice under different OpenBLAS kernels (by hand, never in CI) and compare the hashes::

    .venv/bin/python scripts/sim_determinism.py insert_peg
    OPENBLAS_CORETYPE=Sandybridge .venv/bin/python scripts/sim_determinism.py insert_peg

Equal hashes mean bit-identical reached poses and measured forces (see docs/results.md, "Reproducible sim
outcomes across CPUs").
"""

from __future__ import annotations

import argparse
import hashlib

from fp2_plugins.mujoco.rollouts import run_expert
from fp2_plugins.mujoco.tasks import make_task_env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("task", help="task name, e.g. insert_peg")
    parser.add_argument("--seed", type=int, default=300, help="first seed (default 300)")
    parser.add_argument("--episodes", type=int, default=3, help="episodes (default 3)")
    args = parser.parse_args()
    env = make_task_env(args.task, render_images=False)
    digest = hashlib.sha256()
    try:
        for seed in range(args.seed, args.seed + args.episodes):
            episode = run_expert(env, seed)
            digest.update(episode.reached_poses.tobytes())
            digest.update(episode.forces_tcp.tobytes())
            print(f"seed {seed}: success {episode.success}, {episode.steps} steps")
    finally:
        env.close()
    print(f"hash {digest.hexdigest()[:16]}")


if __name__ == "__main__":
    main()

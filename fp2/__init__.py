"""FP2: equip a frozen robotic foundation model with downstream force control.

Importing ``fp2`` is cheap: nothing here imports torch-heavy lerobot modules. Backends, tasks and
robots are discovered through the ``fp2`` entry-point group (see :mod:`fp2.plugins`). The names below
are what a user needs from Python; each is imported on first use (:mod:`fp2.lazy`)::

    import fp2
    run = fp2.load_run("runs/peg")                       # run.json or a folder of stage outputs
    stack = fp2.load_policy_stack(run, task="insert_peg")  # frozen RFM + ψ + π_F
    log = fp2.roll_out("insert_peg", stack, seed=100_000)  # one sim episode (EpisodeLog)
    fp2.plot_force_traces("force.png", fp2.demo_forces(run, "insert_peg"),
                          {"fp2": log.steps["measured_wrench_tcp"][:, :3]}, title="insert_peg")
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from fp2.lazy import lazy_exports

__version__ = "0.1.0"

if TYPE_CHECKING:
    from fp2.evaluation.plots import plot_force_traces
    from fp2.evaluation.rollout import demo_forces, load_policy_stack, roll_out
    from fp2.evaluation.run_eval import EvalSpec, evaluate
    from fp2.evaluation.run_layout import RunLayout, load_run
    from fp2.plugins import get_plugin_manager
    from fp2.runtime import EpisodeLog, PolicyStack, RuntimeConfig, run_episode

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "load_run": "fp2.evaluation.run_layout",
        "RunLayout": "fp2.evaluation.run_layout",
        "load_policy_stack": "fp2.evaluation.rollout",
        "roll_out": "fp2.evaluation.rollout",
        "demo_forces": "fp2.evaluation.rollout",
        "plot_force_traces": "fp2.evaluation.plots",
        "EvalSpec": "fp2.evaluation.run_eval",
        "evaluate": "fp2.evaluation.run_eval",
        "get_plugin_manager": "fp2.plugins",
        "PolicyStack": "fp2.runtime",
        "RuntimeConfig": "fp2.runtime",
        "run_episode": "fp2.runtime",
        "EpisodeLog": "fp2.runtime",
    },
)

__all__ = [
    "EpisodeLog",
    "EvalSpec",
    "PolicyStack",
    "RunLayout",
    "RuntimeConfig",
    "__version__",
    "demo_forces",
    "evaluate",
    "get_plugin_manager",
    "load_policy_stack",
    "load_run",
    "plot_force_traces",
    "roll_out",
    "run_episode",
]

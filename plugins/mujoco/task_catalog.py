"""The names, gymnasium ids, instructions and descriptions of FP2's MuJoCo tasks, importable without MuJoCo
or gymnasium.

The plugin loader reads this table to list the tasks (``fp2 plugins``); the task modules themselves are
imported by :func:`fp2_plugins.mujoco.tasks.build_builtin_task` when a task is built.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TaskEntry:
    name: str
    module: str
    gym_id: str
    instruction: str  # what demos record and the RFM is told
    description: str


TASKS: dict[str, TaskEntry] = {
    e.name: e
    for e in (
        TaskEntry(
            "flip_box",
            "fp2_plugins.mujoco.tasks.flip_box",
            "fp2/FlipBox-v0",
            "flip the box up onto its side against the stop",
            "pivot a box about an edge against a wall until it stands (contact point and force vary)",
        ),
        TaskEntry(
            "insert_ev_charger",
            "fp2_plugins.mujoco.tasks.insert_ev_charger",
            "fp2/InsertEVCharger-v0",
            "insert the charger plug into the socket",
            "insert a charger plug into a socket whose detent needs a large axial force",
        ),
        TaskEntry(
            "insert_peg",
            "fp2_plugins.mujoco.tasks.insert_peg",
            "fp2/InsertPeg-v0",
            "insert the peg into the hole",
            "insert a round peg into a hole with tight clearance and a small chamfer",
        ),
        TaskEntry(
            "wipe_curve",
            "fp2_plugins.mujoco.tasks.wipe_curve",
            "fp2/WipeCurve-v0",
            "wipe the marked regions of the curved surface",
            "wipe marked regions of a curved surface while keeping the contact force in a band (CR)",
        ),
    )
}

"""The feature schema of FP2 demonstration datasets (LeRobotDataset v3, lerobot key conventions).

The wrench feature is what lerobot lacks natively (its issue #1124). Its spec travels in the feature's
own metadata (``features["observation.wrench"]["info"]``) so that any reader can tell frame, units
and sign without FP2. The layout ``[fx, fy, fz, tx, ty, tz]`` matches the 6-D ``wrench`` feature type
proposed to lerobot, so datasets recorded with other tools that follow it load unchanged.
"""

from __future__ import annotations

from typing import Any

POSE_NAMES: tuple[str, ...] = ("x", "y", "z", "qw", "qx", "qy", "qz", "gripper")
WRENCH_NAMES: tuple[str, ...] = ("fx", "fy", "fz", "tx", "ty", "tz")
TWIST_NAMES: tuple[str, ...] = ("vx", "vy", "vz", "wx", "wy", "wz")
WRENCH_KEY = "observation.wrench"
FP2_META_FILE = "fp2.json"  # in <dataset>/meta/: which task/variant/seeds produced a sim dataset
# Key in the wrench feature's ``info`` naming the FP2 task that recorded the dataset. Feature ``info``
# blocks are carried over by lerobot's own dataset tools (lerobot-edit-dataset: delete_episodes, split,
# remove_feature, convert to video), which drop unknown files such as meta/fp2.json.
RECORDED_TASK_INFO_KEY = "fp2_task"
TWIST_KEY = "observation.twist"

WRENCH_FEATURE_INFO: dict[str, Any] = {
    "convention": "robot_on_environment",  # the wrench the robot applies to the world (not the sensed one)
    "reference_point": "tcp",
    "frame": "tcp",  # components expressed in the TCP frame
    "units": ["N", "N", "N", "Nm", "Nm", "Nm"],
    "rate_hz": 50,
    "gravity_compensated": True,  # the tool's weight is removed
    "filter": "first-order low-pass",
}

# Ground truth recorded by FP2's scripted sim experts (absent from real-robot datasets).
EXPERT_LABEL_KEYS: dict[str, tuple[int, str]] = {
    "expert.frame": (6, "interaction frame Σ relative to the TCP, 6-D rotation (first two columns)"),
    "expert.mask": (6, "selection mask S in Σ (1 = force-controlled), [fx fy fz tx ty tz]"),
    "expert.wrench": (6, "desired wrench Ŵ in Σ, robot-on-environment, N / Nm"),
    "expert.phase": (1, "the expert's phase index (task-specific)"),
}


def demo_features(
    cameras: tuple[str, ...] = ("global", "wrist"),
    image_hw: tuple[int, int] = (64, 64),
    *,
    with_twist: bool = True,
    with_expert_labels: bool = True,
    action_names: tuple[str, ...] = POSE_NAMES,
    task: str | None = None,
) -> dict[str, dict[str, Any]]:
    """``features`` for ``LeRobotDataset.create``: images (PNG), state, wrench, twist, action, labels.

    ``task`` (the FP2 sim task recording it) goes into the wrench feature's ``info`` (see
    :data:`RECORDED_TASK_INFO_KEY`); label recovery picks its preset from it.
    """
    h, w = image_hw
    feats: dict[str, dict[str, Any]] = {}
    for cam in cameras:
        feats[f"observation.images.{cam}"] = {
            "dtype": "image",
            "shape": (h, w, 3),
            "names": ["height", "width", "channels"],
        }
    feats["observation.state"] = {
        "dtype": "float32",
        "shape": (len(POSE_NAMES),),
        "names": list(POSE_NAMES),
        "info": {"frame": "base", "units": "m, unit quaternion wxyz, gripper opening in [0, 1]"},
    }
    feats[WRENCH_KEY] = {
        "dtype": "float32",
        "shape": (6,),
        "names": list(WRENCH_NAMES),
        "info": dict(WRENCH_FEATURE_INFO) | ({RECORDED_TASK_INFO_KEY: task} if task is not None else {}),
    }
    if with_twist:
        feats[TWIST_KEY] = {
            "dtype": "float32",
            "shape": (6,),
            "names": list(TWIST_NAMES),
            "info": {"frame": "tcp", "units": ["m/s"] * 3 + ["rad/s"] * 3},
        }
    feats["action"] = {
        "dtype": "float32",
        "shape": (len(action_names),),
        "names": list(action_names),
        "info": {
            "meaning": "TCP pose reached at the next step (pose-recording teleoperation)",
            "frame": "base",
        },
    }
    if with_expert_labels:
        for key, (dim, meaning) in EXPERT_LABEL_KEYS.items():
            feats[key] = {"dtype": "float32", "shape": (dim,), "names": None, "info": {"meaning": meaning}}
    return feats

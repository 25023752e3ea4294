"""FP2's four MuJoCo tasks as lerobot environments: ``lerobot-eval --env.type=fp2`` runs a lerobot policy.

Importing this package registers :class:`FP2EnvConfig` under the name ``fp2`` in lerobot's ``EnvConfig``
registry (and, through :mod:`fp2_plugins.mujoco.tasks`, the ``fp2/<Task>-v0`` gymnasium ids). lerobot
0.6.1 imports such a package when asked on its command line::

    lerobot-eval --env.discover_packages_path=fp2_plugins.lerobot_env --env.type=fp2 \\
        --env.task=insert_peg --policy.path=DIR --eval.n_episodes=10 --eval.batch_size=1

(lerobot auto-imports only distributions named ``lerobot_env_*``; FP2's is ``fp2``.) The env takes the
8-D pose + gripper action of FP2's datasets (:mod:`fp2_plugins.mujoco.pose_action`) and observes
``pixels/{global,wrist}`` → ``observation.images.{global,wrist}``, ``agent_pos`` → ``observation.state``
(the keys of ``fp2 demos`` datasets); ``wrench`` reaches the policy as ``observation.wrench``, undeclared.
Importing this package imports lerobot (and torch); nothing in FP2 imports it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from fp2.backend import TCP_POSE_QUAT_GRIPPER
from fp2_plugins.mujoco.task_catalog import TASKS

CAMERAS: tuple[str, ...] = ("global", "wrist")  # fp2_plugins.mujoco.task_env.CAMERAS, without MuJoCo
POSE_DIM = len(TCP_POSE_QUAT_GRIPPER.names)


def _features() -> dict[str, PolicyFeature]:
    return {
        ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(POSE_DIM,)),
        "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(POSE_DIM,)),
    }


def _features_map() -> dict[str, str]:
    return {ACTION: ACTION, "agent_pos": OBS_STATE} | {f"pixels/{c}": f"{OBS_IMAGES}.{c}" for c in CAMERAS}


@EnvConfig.register_subclass("fp2")
@dataclass
class FP2EnvConfig(EnvConfig):
    """One FP2 task as a lerobot env.

    ``task``: ``flip_box``, ``insert_ev_charger``, ``insert_peg`` or ``wipe_curve``. ``episode_length``
    is in 50 Hz env steps; ``variant`` picks a held-out variant (each task module's ``VARIANTS``);
    ``render_images=False`` drops the cameras.
    """

    task: str | None = "insert_peg"
    fps: int = 50
    episode_length: int = 400
    image_size: int = 96
    render_images: bool = True
    variant: str | None = None
    render_mode: str = "rgb_array"
    features: dict[str, PolicyFeature] = field(default_factory=_features)
    features_map: dict[str, str] = field(default_factory=_features_map)

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"env.task={self.task!r}: expected one of {sorted(TASKS)}")
        if self.episode_length < 1:
            raise ValueError(f"env.episode_length={self.episode_length}: expected a positive int")
        if self.render_images:
            shape = (self.image_size, self.image_size, 3)
            for cam in CAMERAS:
                self.features[f"pixels/{cam}"] = PolicyFeature(type=FeatureType.VISUAL, shape=shape)

    @property
    def package_name(self) -> str:
        """Importing it registers the gym ids (lerobot imports it when the id is missing)."""
        return "fp2_plugins.mujoco.tasks"

    @property
    def gym_id(self) -> str:
        return TASKS[self.task].gym_id

    @property
    def gym_kwargs(self) -> dict:
        return {
            "action_view": "pose",
            "variant": self.variant,
            "render_images": self.render_images,
            "image_size": self.image_size,
            "episode_steps": self.episode_length,
            "max_episode_steps": self.episode_length,
            "render_mode": self.render_mode,
        }


__all__ = ["FP2EnvConfig"]

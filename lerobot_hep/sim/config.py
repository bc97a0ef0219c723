"""LeRobot env type ``hep_sim``: ``lerobot-eval --env.type=hep_sim --env.task=pick_lift ...``.

Importing this module registers the config with LeRobot and the gymnasium ids; it does not import mujoco (the
env module is imported by gym.make inside each (sub)process). :class:`PointCloudEnvConfig` holds what every
point-cloud env of this project shares (the Meta-World wrapper's config builds on it too).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from lerobot_hep.pointcloud import OBS_POINT_CLOUD, camera_names
from lerobot_hep.sim.constants import DEFAULT_IMAGE_SIZE
from lerobot_hep.sim.registration import TASK_NAMES, gym_id


@dataclass
class PointCloudEnvConfig(EnvConfig):
    """Options shared by the point-cloud envs (not registered itself; ``hep_sim`` and ``hep_metaworld`` are).

    ``features`` (env keys): ``action`` (D,), ``agent_pos`` (D,) STATE, ``point_cloud`` (N, 6) STATE (lerobot has no
    point-cloud feature type; datasets map it to STATE too), ``pixels/<cam>`` (H, W, 3) VISUAL. ``features_map``
    renames them to ``action``, ``observation.state``, ``observation.point_cloud`` and ``observation.images.<cam>``
    (the dataset keys written by ``lerobot_hep.sim.generate``). Subclasses set ``state_dim`` (D), ``package_name``,
    ``gym_id`` and validate their task.
    """

    state_dim: ClassVar[int]  # length of agent_pos and of the action

    episode_length: int | None = None  # steps before truncation; None: the env's own limit
    num_points: int = 1024  # points per cloud after farthest-point sampling
    observation_height: int = DEFAULT_IMAGE_SIZE[0]  # camera image height (pixels)
    observation_width: int = DEFAULT_IMAGE_SIZE[1]  # camera image width (pixels)
    cameras: str = ""  # comma-separated cameras fused into the point cloud
    pixel_cameras: str = ""  # comma-separated cameras returned as images (empty string: none)
    depth_noise: bool = False  # add depth-camera noise to the renders
    sampling: str = "fps"  # how the cloud is subsampled to num_points ("fps" or "random")
    render_mode: str = "rgb_array"  # gymnasium render mode (videos of lerobot-eval)
    visualization_height: int = 240  # rendered video height (pixels)
    visualization_width: int = 320  # rendered video width (pixels)
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {ACTION: ACTION, "agent_pos": OBS_STATE, "point_cloud": OBS_POINT_CLOUD}
    )

    def __post_init__(self):
        self.features[ACTION] = PolicyFeature(type=FeatureType.ACTION, shape=(self.state_dim,))
        self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(self.state_dim,))
        self.features["point_cloud"] = PolicyFeature(type=FeatureType.STATE, shape=(self.num_points, 6))
        for cam in camera_names(self.pixel_cameras):
            key = f"pixels/{cam}"
            self.features[key] = PolicyFeature(
                type=FeatureType.VISUAL, shape=(self.observation_height, self.observation_width, 3)
            )
            self.features_map[key] = f"{OBS_IMAGES}.{cam}"

    @property
    def gym_kwargs(self) -> dict:
        kwargs = {
            "num_points": self.num_points,
            "observation_height": self.observation_height,
            "observation_width": self.observation_width,
            "cameras": self.cameras,
            "pixel_cameras": self.pixel_cameras,
            "depth_noise": self.depth_noise,
            "sampling": self.sampling,
            "render_mode": self.render_mode,
            "visualization_height": self.visualization_height,
            "visualization_width": self.visualization_width,
        }
        if self.episode_length is not None:
            kwargs["episode_length"] = self.episode_length
            kwargs["max_episode_steps"] = self.episode_length  # gym.make's TimeLimit
        return kwargs


@EnvConfig.register_subclass("hep_sim")
@dataclass
class HEPSimEnvConfig(PointCloudEnvConfig):
    """Options of the MuJoCo UR5e suite (see :class:`lerobot_hep.sim.env.HEPSimEnv`); actions and states are pose10
    (D = 10). ``episode_length`` defaults to the task's ``max_steps``."""

    state_dim: ClassVar[int] = 10

    task: str = "pick_lift"
    fps: int = 10
    cameras: str = "front,left,right"
    pixel_cameras: str = "front"
    spawn_region: tuple[float, float, float, float] | None = None  # x_min, y_min, x_max, y_max (m); None: all
    object_yaw_range: tuple[float, float] | None = None  # degrees, objects' yaw drawn in it; None: the full circle

    def __post_init__(self):
        if self.task not in TASK_NAMES:
            raise ValueError(f"hep_sim: unknown task {self.task!r}; available: {list(TASK_NAMES)}")
        for name, n in (("spawn_region", 4), ("object_yaw_range", 2)):
            value = getattr(self, name)
            if value is not None and len(value) != n:
                raise ValueError(f"hep_sim: {name} takes {n} numbers, got {list(value)}")
        super().__post_init__()

    @property
    def package_name(self) -> str:
        return "lerobot_hep.sim.registration"

    @property
    def gym_id(self) -> str:
        return gym_id(self.task)

    @property
    def gym_kwargs(self) -> dict:
        kwargs = super().gym_kwargs
        if self.spawn_region is not None:
            kwargs["spawn_region"] = tuple(self.spawn_region)
        if self.object_yaw_range is not None:
            kwargs["object_yaw_range"] = tuple(self.object_yaw_range)
        return kwargs

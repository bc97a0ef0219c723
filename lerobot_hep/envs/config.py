"""What the LeRobot env configs of every point-cloud suite share (``hep_sim`` and ``hep_metaworld`` build on it).

Importing this module imports neither mujoco nor any suite.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from lerobot_hep.envs.suites import Suite
from lerobot_hep.pointcloud import DEFAULT_IMAGE_SIZE, OBS_POINT_CLOUD, camera_names


@dataclass
class PointCloudEnvConfig(EnvConfig):
    """Options shared by the point-cloud envs (not registered itself; ``hep_sim`` and ``hep_metaworld`` are).

    ``features`` (env keys): ``action`` (D,), ``agent_pos`` (D,) STATE, ``point_cloud`` (N, 6) STATE (lerobot has no
    point-cloud feature type; datasets map it to STATE too), ``pixels/<cam>`` (H, W, 3) VISUAL. ``features_map``
    renames them to ``action``, ``observation.state``, ``observation.point_cloud`` and ``observation.images.<cam>``
    (the dataset keys written by ``lerobot_hep.envs.generate``). Subclasses set ``state_dim`` (D) and ``suite``
    (which gives ``package_name``, ``gym_id`` and the known tasks).
    """

    state_dim: ClassVar[int]  # length of agent_pos and of the action
    suite: ClassVar[Suite]  # the suite the env belongs to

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
        if self.task not in self.suite.tasks:
            raise ValueError(f"{self.suite.env_type}: unknown task {self.task!r}; available: {list(self.suite.tasks)}")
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
    def package_name(self) -> str:
        return self.suite.package  # LeRobot imports it (registering the gymnasium ids) before gym.make

    @property
    def gym_id(self) -> str:
        return self.suite.gym_id(self.task)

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

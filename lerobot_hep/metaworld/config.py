"""LeRobot env type ``hep_metaworld``: ``lerobot-eval --env.type=hep_metaworld --env.task=reach-v3 ...``.

Importing this module registers the config with LeRobot and the gymnasium ids; it imports neither metaworld nor
mujoco (gym.make imports the env module inside each (sub)process).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from lerobot_hep.metaworld import constants as C
from lerobot_hep.metaworld.registration import gym_id

OBS_POINT_CLOUD = "observation.point_cloud"


@EnvConfig.register_subclass("hep_metaworld")
@dataclass
class HEPMetaWorldEnvConfig(EnvConfig):
    """Options of the Meta-World wrapper (see :class:`lerobot_hep.metaworld.env.HEPMetaWorldEnv`).

    ``features`` (env keys): ``action`` (4,), ``agent_pos`` (4,) STATE, ``point_cloud`` (N, 6) STATE, ``pixels/<cam>``
    (H, W, 3) VISUAL; ``features_map`` renames them to ``action``, ``observation.state``, ``observation.point_cloud``
    and ``observation.images.<cam>`` (the keys ``python -m lerobot_hep.sim.generate --suite metaworld`` writes).
    """

    task: str = "reach-v3"
    fps: int = C.RENDER_FPS
    episode_length: int | None = None  # default: Meta-World's 500 steps
    num_points: int = 1024
    observation_height: int = C.DEFAULT_IMAGE_SIZE[0]
    observation_width: int = C.DEFAULT_IMAGE_SIZE[1]
    cameras: str = ",".join(C.CAMERAS)  # fused into the point cloud
    pixel_cameras: str = ",".join(C.PIXEL_CAMERAS)  # returned as images (empty string: none)
    depth_noise: bool = False
    sampling: str = "fps"
    render_mode: str = "rgb_array"
    visualization_height: int = 240
    visualization_width: int = 320
    fast_render: bool = True
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(4,))}
    )
    features_map: dict[str, str] = field(
        default_factory=lambda: {ACTION: ACTION, "agent_pos": OBS_STATE, "point_cloud": OBS_POINT_CLOUD}
    )

    def __post_init__(self):
        if self.task not in C.TASKS:
            raise ValueError(f"hep_metaworld: unknown task {self.task!r}; available: {list(C.TASK_NAMES)}")
        for cam in [*self._names(self.cameras), *self._pixel_cameras]:
            if cam not in C.ALL_CAMERAS:
                raise ValueError(f"hep_metaworld: unknown camera {cam!r}; available: {list(C.ALL_CAMERAS)}")
        self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(4,))
        self.features["point_cloud"] = PolicyFeature(type=FeatureType.STATE, shape=(self.num_points, 6))
        for cam in self._pixel_cameras:
            key = f"pixels/{cam}"
            self.features[key] = PolicyFeature(
                type=FeatureType.VISUAL, shape=(self.observation_height, self.observation_width, 3)
            )
            self.features_map[key] = f"{OBS_IMAGES}.{cam}"

    @staticmethod
    def _names(text: str) -> list[str]:
        return [c.strip() for c in text.split(",") if c.strip()]

    @property
    def _pixel_cameras(self) -> list[str]:
        return self._names(self.pixel_cameras)

    @property
    def package_name(self) -> str:
        return "lerobot_hep.metaworld.registration"

    @property
    def gym_id(self) -> str:
        return gym_id(self.task)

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
            "fast_render": self.fast_render,
        }
        if self.episode_length is not None:
            kwargs["episode_length"] = self.episode_length
            kwargs["max_episode_steps"] = self.episode_length  # gym.make's TimeLimit
        return kwargs

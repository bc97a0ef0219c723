"""LeRobot env type ``hep_metaworld``: ``lerobot-eval --env.type=hep_metaworld --env.task=reach-v3 ...``.

Importing this module registers the config with LeRobot and the gymnasium ids; it imports neither metaworld nor
mujoco (gym.make imports the env module inside each (sub)process).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from lerobot.envs.configs import EnvConfig

from lerobot_hep.envs.config import PointCloudEnvConfig
from lerobot_hep.envs.suites import Suite
from lerobot_hep.metaworld import constants as C
from lerobot_hep.metaworld.registration import SUITE
from lerobot_hep.pointcloud import camera_names


@EnvConfig.register_subclass("hep_metaworld")
@dataclass
class HEPMetaWorldEnvConfig(PointCloudEnvConfig):
    """Options of the Meta-World wrapper (see :class:`lerobot_hep.metaworld.env.HEPMetaWorldEnv`); actions and
    states are ``[x, y, z, gripper]`` (D = 4). ``episode_length`` defaults to Meta-World's 500 steps; the keys are
    those ``python -m lerobot_hep.envs.generate --suite metaworld`` writes."""

    state_dim: ClassVar[int] = len(C.STATE_NAMES)
    suite: ClassVar[Suite] = SUITE

    task: str = "reach-v3"
    fps: int = C.RENDER_FPS
    observation_height: int = C.DEFAULT_IMAGE_SIZE[0]
    observation_width: int = C.DEFAULT_IMAGE_SIZE[1]
    cameras: str = ",".join(C.CAMERAS)
    pixel_cameras: str = ",".join(C.PIXEL_CAMERAS)
    fast_render: bool = True  # no shadows, reflections or skybox (the cloud's geometry is unaffected)

    def __post_init__(self):
        for cam in [*camera_names(self.cameras), *camera_names(self.pixel_cameras)]:
            if cam not in C.ALL_CAMERAS:
                raise ValueError(f"hep_metaworld: unknown camera {cam!r}; available: {list(C.ALL_CAMERAS)}")
        super().__post_init__()

    @property
    def gym_kwargs(self) -> dict:
        return {**super().gym_kwargs, "fast_render": self.fast_render}

"""LeRobot env type ``hep_sim``: ``lerobot-eval --env.type=hep_sim --env.task=pick_lift ...``.

Importing this module registers the config with LeRobot and the gymnasium ids; it does not import mujoco (the
env module is imported by gym.make inside each (sub)process).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from lerobot.envs.configs import EnvConfig

from lerobot_hep.envs.config import PointCloudEnvConfig
from lerobot_hep.envs.suites import Suite
from lerobot_hep.sim import constants as C
from lerobot_hep.sim.registration import SUITE


@EnvConfig.register_subclass("hep_sim")
@dataclass
class HEPSimEnvConfig(PointCloudEnvConfig):
    """Options of the MuJoCo UR5e suite (see :class:`lerobot_hep.sim.env.HEPSimEnv`); actions and states are pose10
    (D = 10). ``episode_length`` defaults to the task's ``max_steps``."""

    state_dim: ClassVar[int] = 10

    suite: ClassVar[Suite] = SUITE

    task: str = "pick_lift"
    fps: int = C.CONTROL_HZ
    cameras: str = ",".join(C.CAMERAS)
    pixel_cameras: str = ",".join(C.PIXEL_CAMERAS)
    spawn_region: tuple[float, float, float, float] | None = None  # x_min, y_min, x_max, y_max (m); None: all
    object_yaw_range: tuple[float, float] | None = None  # degrees, objects' yaw drawn in it; None: the full circle

    def __post_init__(self):
        for name, n in (("spawn_region", 4), ("object_yaw_range", 2)):
            value = getattr(self, name)
            if value is not None and len(value) != n:
                raise ValueError(f"hep_sim: {name} takes {n} numbers, got {list(value)}")
        super().__post_init__()

    @property
    def gym_kwargs(self) -> dict:
        kwargs = super().gym_kwargs
        if self.spawn_region is not None:
            kwargs["spawn_region"] = tuple(self.spawn_region)
        if self.object_yaw_range is not None:
            kwargs["object_yaw_range"] = tuple(self.object_yaw_range)
        return kwargs

"""Meta-World in the suite registry, and its gymnasium ids ``hep_metaworld/<task>-v0`` (no metaworld / mujoco
import).

``gym.make("hep_metaworld/reach-v3-v0", num_points=1024)`` builds :class:`lerobot_hep.metaworld.env.HEPMetaWorldEnv`.
"""

from __future__ import annotations

from lerobot_hep.envs.suites import Suite, register_suite
from lerobot_hep.metaworld.constants import TASK_NAMES

SUITE = register_suite(Suite(name="metaworld", package="lerobot_hep.metaworld", env_type="hep_metaworld",
                             env_class_path="lerobot_hep.metaworld.env:HEPMetaWorldEnv", tasks=TASK_NAMES,
                             preset="hep_metaworld_cpu", title="Meta-World"))

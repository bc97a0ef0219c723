"""lerobot-hep: the Hierarchical Equivariant Policy (ICML 2025) as a LeRobot plugin.

Importing this package registers, without importing anything heavy (no escnn, mujoco or device SDKs):
the ``hep`` policy config (``--policy.type=hep``), the DP3-style baseline's config (``--policy.type=dp3``), the
``hep_sim`` env config (``--env.type=hep_sim``), the ``hep_metaworld`` env config (``--env.type=hep_metaworld``,
Meta-World; metaworld itself is imported lazily), the ``ur5e`` robot (``--robot.type=ur5e``) and the ``spacemouse``
teleoperator (``--teleop.type=spacemouse``).
LeRobot's CLIs import it through the ``lerobot_policy_hep`` shim. Where LeRobot's dataset module is already loaded (its
CLIs load it first), it also speeds up LeRobot 0.6.1's ``delta_timestamps`` queries (:mod:`.dataset_queries`).
"""

import sys

from .baselines.dp3.configuration_dp3 import DP3Config
from .metaworld.config import HEPMetaWorldEnvConfig
from .policy.configuration_hep import HEPConfig
from .real import SpaceMouseConfig, UR5eConfig
from .sim.config import HEPSimEnvConfig
from .version import __version__

if "lerobot.datasets.dataset_reader" in sys.modules:
    from .dataset_queries import install

    install()

__all__ = ["DP3Config", "HEPConfig", "HEPMetaWorldEnvConfig", "HEPSimEnvConfig", "SpaceMouseConfig", "UR5eConfig",
           "__version__"]

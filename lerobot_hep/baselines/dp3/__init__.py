"""A DP3-style point-cloud diffusion policy (``--policy.type=dp3``), a baseline for HEP.

Importing this registers the config; the processor module is light (no escnn). LeRobot's factory imports
``modeling_dp3`` by naming convention when a policy is built. See ``docs/dp3.md``.
"""

from .configuration_dp3 import DP3Config
from .processor_dp3 import make_dp3_pre_post_processors

__all__ = ["DP3Config", "make_dp3_pre_post_processors"]

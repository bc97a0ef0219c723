"""The HEP policy (``--policy.type=hep``).

Importing this registers the config and the ``hep_point_cloud_processor`` step (saved pipelines name it, so it must
be registered before a checkpoint's processors are loaded). Neither imports escnn; LeRobot's factory imports
``modeling_hep`` by naming convention when a policy is built.
"""

from .configuration_hep import HEPConfig
from .processor_hep import HEPPointCloudProcessorStep, make_hep_pre_post_processors

__all__ = ["HEPConfig", "HEPPointCloudProcessorStep", "make_hep_pre_post_processors"]

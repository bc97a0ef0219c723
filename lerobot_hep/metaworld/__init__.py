"""Meta-World (V3, ``metaworld==3.0.0``) as a point-cloud benchmark for HEP, in the translation-only action space.

Importing this package only registers the suite (``SUITE``) and its gymnasium ids ``hep_metaworld/<task>-v0`` (no
metaworld / mujoco import); the env is :class:`lerobot_hep.metaworld.env.HEPMetaWorldEnv`, the LeRobot env type
``hep_metaworld`` lives in ``lerobot_hep.metaworld.config``. Demos:
``python -m lerobot_hep.envs.generate --suite metaworld --task reach-v3 ...``.
See ``docs/metaworld.md``.
"""

from lerobot_hep.metaworld.constants import CAMERAS, STATE_NAMES, TASK_NAMES, WORKSPACE_MAX, WORKSPACE_MIN
from lerobot_hep.metaworld.registration import SUITE

__all__ = ["CAMERAS", "STATE_NAMES", "SUITE", "TASK_NAMES", "WORKSPACE_MAX", "WORKSPACE_MIN"]

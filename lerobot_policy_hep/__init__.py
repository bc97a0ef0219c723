"""Name LeRobot's plugin discovery imports (distribution ``lerobot_policy_hep``); the code lives in ``lerobot_hep``."""

import lerobot_hep  # noqa: F401  (registers the ``hep`` policy, the ``hep_sim`` env, the ``ur5e`` robot, ...)

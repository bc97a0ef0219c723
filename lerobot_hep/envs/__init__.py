"""What the simulated point-cloud suites share (the UR5e suite ``lerobot_hep.sim`` and the Meta-World wrapper
``lerobot_hep.metaworld`` build on it and never import each other).

- ``base``: :class:`~lerobot_hep.envs.base.PointCloudEnv`, the gymnasium env (observation space, seeded reset,
  fused cloud, pixels, rendering) with hooks for a suite's world;
- ``config``: :class:`~lerobot_hep.envs.config.PointCloudEnvConfig`, the LeRobot env config they share;
- ``headless_mujoco``: the ``mujoco`` import for headless GL and a renderer cache;
- ``expert`` / ``demos``: the :class:`~lerobot_hep.envs.expert.Expert` protocol and expert rollouts
  (``python -m lerobot_hep.envs.demos`` prints the experts' success rates);
- ``generate``: expert demos written as a LeRobotDataset (``python -m lerobot_hep.envs.generate``);
- ``suites``: the suite registry the suites add themselves to.

Importing this package imports nothing heavy.
"""

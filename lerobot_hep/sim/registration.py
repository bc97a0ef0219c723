"""The UR5e suite in the suite registry, and its gymnasium ids ``hep_sim/<task>-v0`` (no mujoco import).

``gym.make("hep_sim/pick_lift-v0", num_points=1024)`` builds :class:`lerobot_hep.sim.env.HEPSimEnv` lazily.
"""

from __future__ import annotations

from lerobot_hep.envs.suites import Suite, register_suite

TASK_NAMES = ("reach_target", "pick_lift", "push_button", "slide_block", "stack_blocks", "open_drawer")

SUITE = register_suite(Suite(name="sim", package="lerobot_hep.sim", env_type="hep_sim",
                             env_class_path="lerobot_hep.sim.env:HEPSimEnv", tasks=TASK_NAMES, preset="hep_cpu",
                             title="UR5e suite", env_options=("spawn_region", "object_yaw_range")))

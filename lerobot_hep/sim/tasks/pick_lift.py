"""Pick and lift: grasp the red block and lift it 8 cm."""

from __future__ import annotations

import numpy as np

from lerobot_hep.sim.expert import Keyframe
from lerobot_hep.sim.tasks.base import BLOCK_HALF, Task, block_xml, free_body_pose, set_free_body


class PickLift(Task):
    name = "pick_lift"
    description = "pick up the red block and lift it"
    max_steps = 80
    keypose_yaw_symmetry = 4  # a cube's sides
    lift_height = 0.08
    objects_xml = block_xml("block", "0.85 0.2 0.15 1")

    def reset(self, scene, rng):
        self.block_pos = np.r_[self.sample_xy(rng), BLOCK_HALF]
        self.block_yaw = self.sample_yaw(rng)
        set_free_body(scene, "block_joint", self.block_pos, self.block_yaw)

    def is_success(self, scene) -> bool:
        return self.outcome(scene)["block_lift"] > self.lift_height

    def outcome(self, scene) -> dict[str, float]:
        return {"block_lift": float(free_body_pose(scene, "block_joint")[0][2] - BLOCK_HALF)}  # above resting

    def keyframes(self, scene, start_yaw):
        x, y, _ = self.block_pos
        yaw = self.nearest_keyframe_yaw(self.block_yaw, start_yaw)
        return [
            Keyframe((x, y, 0.12), yaw, 0.0, "pre_grasp", speed=0.035),
            Keyframe((x, y, BLOCK_HALF), yaw, 0.0, "grasp", speed=0.02, pause=2),
            Keyframe((x, y, BLOCK_HALF), yaw, 1.0, "close", pause=4),
            Keyframe((x, y, 0.20), yaw, 1.0, "lift", speed=0.025),
        ]

"""Stack blocks: put the red block on top of the blue block and let go."""

from __future__ import annotations

import numpy as np

from lerobot_hep.sim.expert import Keyframe
from lerobot_hep.sim.tasks.base import BLOCK_HALF, Task, block_xml, free_body_pose, set_free_body


class StackBlocks(Task):
    name = "stack_blocks"
    keypose_yaw_symmetry = 4  # a cube's sides
    description = "stack the red block on the blue block"
    max_steps = 120
    min_separation = 0.1
    objects_xml = block_xml("red_block", "0.85 0.2 0.15 1") + block_xml("blue_block", "0.15 0.3 0.85 1")

    def reset(self, scene, rng):
        self.red_xy = self.sample_xy(rng)
        for _ in range(1000):
            self.blue_xy = self.sample_xy(rng)
            if np.linalg.norm(self.blue_xy - self.red_xy) >= self.min_separation:
                break
        self.red_yaw, self.blue_yaw = self.sample_yaw(rng, size=2)
        set_free_body(scene, "red_block_joint", np.r_[self.red_xy, BLOCK_HALF], self.red_yaw)
        set_free_body(scene, "blue_block_joint", np.r_[self.blue_xy, BLOCK_HALF], self.blue_yaw)

    def is_success(self, scene) -> bool:
        o = self.outcome(scene)
        on_top = o["red_to_blue_xy"] < 0.02 and abs(o["red_above_blue"] - 2 * BLOCK_HALF) < 0.01
        return bool(on_top and o["gripper"] < 0.3)  # and released

    def outcome(self, scene) -> dict[str, float]:
        """The red block's horizontal distance from the blue one, its height above it (a block's edge when on top)
        and the gripper reading (0 open .. 1 closed)."""
        red, _ = free_body_pose(scene, "red_block_joint")
        blue, _ = free_body_pose(scene, "blue_block_joint")
        return {"red_to_blue_xy": float(np.linalg.norm(red[:2] - blue[:2])), "red_above_blue": float(red[2] - blue[2]),
                "gripper": float(scene.gripper_position())}

    def keyframes(self, scene, start_yaw):
        (rx, ry), (bx, by) = self.red_xy, self.blue_xy
        pick_yaw = self.nearest_keyframe_yaw(self.red_yaw, start_yaw)
        place_yaw = self.nearest_keyframe_yaw(self.blue_yaw, pick_yaw)  # align the cubes' faces
        place_z = 3 * BLOCK_HALF + 0.004
        return [
            Keyframe((rx, ry, 0.12), pick_yaw, 0.0, "pre_grasp", speed=0.035),
            Keyframe((rx, ry, BLOCK_HALF), pick_yaw, 0.0, "grasp", speed=0.02, pause=2),
            Keyframe((rx, ry, BLOCK_HALF), pick_yaw, 1.0, "close", pause=4),
            Keyframe((rx, ry, 0.15), pick_yaw, 1.0, "lift", speed=0.025, pause=2),
            Keyframe((bx, by, 0.15), place_yaw, 1.0, "pre_place", speed=0.03),
            Keyframe((bx, by, place_z), place_yaw, 1.0, "place", speed=0.015, pause=2),
            Keyframe((bx, by, place_z), place_yaw, 0.0, "release", pause=4),
            Keyframe((bx, by, 0.15), place_yaw, 0.0, "retreat", speed=0.025, pause=2),
        ]

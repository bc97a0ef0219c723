"""Slide block: push the red block (without grasping) onto the green target disc 12 cm away."""

from __future__ import annotations

import numpy as np

from lerobot_hep.sim import constants as C
from lerobot_hep.sim.expert import Keyframe
from lerobot_hep.sim.tasks.base import BLOCK_HALF, Task, block_xml, free_body_pose, set_fixed_body, set_free_body

PAD_HALF_X = 0.011  # finger pads are 22 mm wide along the TCP x axis: the pushing faces


class SlideBlock(Task):
    name = "slide_block"
    keypose_yaw_symmetry = 2  # the two spread fingers push alike either way round
    description = "slide the red block onto the green target"
    max_steps = 80
    distance = 0.12
    tolerance = 0.025
    objects_xml = block_xml("block", "0.85 0.2 0.15 1") + (
        '<body name="goal" pos="0.5 0 0.0005"><geom name="goal_geom" type="cylinder" size="0.03 0.0005" '
        'rgba="0.1 0.8 0.2 1" contype="0" conaffinity="0"/></body>')

    def reset(self, scene, rng):
        lo, hi = np.array(C.SPAWN_MIN), np.array(C.SPAWN_MAX)
        for _ in range(1000):  # a block and one of its face normals whose goal also lies in the spawn box
            xy, yaw = self.sample_xy(rng), self.sample_yaw(rng)
            face = yaw + rng.integers(4) * np.pi / 2
            direction = np.array([np.cos(face), np.sin(face)])
            goal = xy + self.distance * direction
            if np.all(goal >= lo) and np.all(goal <= hi):
                break
        self.block_xy, self.block_yaw, self.direction, self.goal = xy, yaw, direction, goal
        set_free_body(scene, "block_joint", np.r_[xy, BLOCK_HALF], yaw)
        set_fixed_body(scene, "goal", np.r_[goal, 0.0005], 0.0)

    def is_success(self, scene) -> bool:
        return self.outcome(scene)["block_to_goal"] < self.tolerance

    def outcome(self, scene) -> dict[str, float]:
        """The block's distance from the goal, and its components along the push (negative: short of the goal)
        and across it."""
        offset = free_body_pose(scene, "block_joint")[0][:2] - self.goal
        across = np.array([-self.direction[1], self.direction[0]])
        return {"block_to_goal": float(np.linalg.norm(offset)), "along_push": float(offset @ self.direction),
                "across_push": float(offset @ across)}

    def keyframes(self, scene, start_yaw):
        u = self.direction
        # TCP x along the push, the two spread fingers (gripper 0.7: 25 mm gap) press the face at two points.
        yaw = self.nearest_keyframe_yaw(float(np.arctan2(u[1], u[0])), start_yaw)
        contact = BLOCK_HALF + PAD_HALF_X
        start = self.block_xy - u * (contact + 0.02)
        end = self.goal - u * contact
        z = 0.022
        return [
            Keyframe((*start, 0.10), yaw, 0.0, "above", speed=0.035, pause=1),
            Keyframe((*start, 0.10), yaw, 0.7, "spread", pause=3),
            Keyframe((*start, z), yaw, 0.7, "lower", speed=0.02, pause=2),
            Keyframe((*end, z), yaw, 0.7, "push", speed=0.012, pause=3),
            Keyframe((*end, 0.10), yaw, 0.7, "retract", speed=0.025, pause=2),
        ]

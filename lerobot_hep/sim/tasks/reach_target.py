"""Reach target: bring the TCP within 2 cm of a floating red sphere."""

from __future__ import annotations

import numpy as np

from lerobot_hep.sim.expert import Keyframe
from lerobot_hep.sim.tasks.base import Task, set_fixed_body


class ReachTarget(Task):
    name = "reach_target"
    description = "reach the red ball"
    max_steps = 40
    tolerance = 0.02
    places_yaw = False  # a sphere
    objects_xml = ('<body name="target" pos="0.5 0 0.15"><geom name="target_geom" type="sphere" size="0.02" '
                   'rgba="0.9 0.1 0.1 1" contype="0" conaffinity="0"/></body>')

    def reset(self, scene, rng):
        self.target = np.r_[self.sample_xy(rng), rng.uniform(0.05, 0.25)]
        set_fixed_body(scene, "target", self.target, 0.0)

    def is_success(self, scene) -> bool:
        return self.outcome(scene)["tcp_to_target"] < self.tolerance

    def outcome(self, scene) -> dict[str, float]:
        return {"tcp_to_target": float(np.linalg.norm(scene.ee_pose()[0] - self.target))}

    def keyframes(self, scene, start_yaw):
        return [Keyframe(tuple(self.target), start_yaw, 0.0, "reach", speed=0.035, pause=3)]

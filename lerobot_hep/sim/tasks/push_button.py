"""Push button: press the red plunger of a button box down by 8 mm (latched: success once pressed)."""

from __future__ import annotations

import numpy as np

from lerobot_hep.sim.expert import Keyframe
from lerobot_hep.sim.tasks.base import Task, set_fixed_body

HOUSING_TOP = 0.03
PLUNGER_TOP = 0.05  # at rest
TRAVEL = 0.012


class PushButton(Task):
    name = "push_button"
    keypose_yaw_symmetry = 4  # the square button's sides
    description = "push the red button"
    max_steps = 50
    press_depth = 0.008
    objects_xml = f"""
    <body name="button" pos="0.5 0 0">
      <geom name="button_housing" type="box" class="object" pos="0 0 0.015" size="0.04 0.04 0.015" rgba="0.25 0.3 0.8 1"/>
      <body name="plunger" pos="0 0 {HOUSING_TOP}">
        <joint name="plunger_joint" type="slide" axis="0 0 1" range="{-TRAVEL} 0" stiffness="300" damping="3"/>
        <geom name="plunger_geom" type="cylinder" class="object" pos="0 0 0.01" size="0.02 0.01" mass="0.02" rgba="0.9 0.1 0.1 1"/>
      </body>
    </body>"""
    # The plunger slides inside the housing; contacts with a world-welded parent are not filtered by default.
    extra_xml = '<contact><exclude body1="button" body2="plunger"/></contact>'

    def reset(self, scene, rng):
        self.button_xy = self.sample_xy(rng, margin=0.01)
        self.button_yaw = self.sample_yaw(rng)
        set_fixed_body(scene, "button", np.r_[self.button_xy, 0.0], self.button_yaw)
        self._adr = scene.model.joint("plunger_joint").qposadr[0]
        self.deepest = 0.0

    def after_step(self, scene) -> None:
        self.deepest = max(self.deepest, -float(scene.data.qpos[self._adr]))

    def is_success(self, scene) -> bool:
        return self.deepest > self.press_depth  # latched: pressed once is enough

    def outcome(self, scene) -> dict[str, float]:
        return {"deepest_press": self.deepest}

    def keyframes(self, scene, start_yaw):
        x, y = self.button_xy
        yaw = self.nearest_keyframe_yaw(self.button_yaw, start_yaw)
        start = tuple(scene.ee_pose()[0])
        # Closed fingers form the pusher; the pads reach 18 mm below the TCP: aim 4 mm past the travel stop.
        z_press = PLUNGER_TOP - TRAVEL + 0.018 - 0.004
        return [
            Keyframe(start, start_yaw, 1.0, "close", pause=4),
            Keyframe((x, y, 0.12), yaw, 1.0, "above", speed=0.035),
            Keyframe((x, y, z_press), yaw, 1.0, "press", speed=0.015),
            Keyframe((x, y, 0.12), yaw, 1.0, "retract", speed=0.03, pause=2),
        ]

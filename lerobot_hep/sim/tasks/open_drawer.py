"""Open drawer: grasp the handle of a small cabinet's drawer and pull it out by 9 cm or more."""

from __future__ import annotations

import numpy as np

from lerobot_hep.sim.expert import Keyframe
from lerobot_hep.sim.tasks.base import Task, set_fixed_body

HANDLE_X = 0.125  # handle bar axis, cabinet frame (front of the cabinet = +x)
HANDLE_Z = 0.065


class OpenDrawer(Task):
    name = "open_drawer"
    keypose_yaw_symmetry = 2  # the two fingers close on the handle either way round
    description = "open the drawer"
    max_steps = 100
    open_distance = 0.09
    pull = 0.13
    objects_xml = f"""
    <body name="cabinet" pos="0.6 0 0">
      <geom class="object" type="box" pos="0 0.095 0.06" size="0.08 0.005 0.06" rgba="0.55 0.42 0.3 1"/>
      <geom class="object" type="box" pos="0 -0.095 0.06" size="0.08 0.005 0.06" rgba="0.55 0.42 0.3 1"/>
      <geom class="object" type="box" pos="-0.075 0 0.06" size="0.005 0.09 0.06" rgba="0.55 0.42 0.3 1"/>
      <geom class="object" type="box" pos="0 0 0.115" size="0.08 0.1 0.005" rgba="0.55 0.42 0.3 1"/>
      <geom class="object" type="box" pos="0 0 0.005" size="0.08 0.1 0.005" rgba="0.55 0.42 0.3 1"/>
      <body name="drawer">
        <joint name="drawer_joint" type="slide" axis="1 0 0" range="0 0.14" damping="4" frictionloss="0.3"/>
        <geom class="object" type="box" pos="0 0 0.015" size="0.07 0.085 0.005" mass="0.1" rgba="0.8 0.75 0.6 1"/>
        <geom class="object" type="box" pos="0 0.083 0.045" size="0.07 0.002 0.03" mass="0.03" rgba="0.8 0.75 0.6 1"/>
        <geom class="object" type="box" pos="0 -0.083 0.045" size="0.07 0.002 0.03" mass="0.03" rgba="0.8 0.75 0.6 1"/>
        <geom class="object" type="box" pos="-0.068 0 0.045" size="0.002 0.085 0.03" mass="0.03" rgba="0.8 0.75 0.6 1"/>
        <geom class="object" type="box" pos="0.085 0 0.06" size="0.005 0.09 0.05" mass="0.08" rgba="0.85 0.8 0.65 1"/>
        <geom class="object" type="box" pos="0.1075 0.035 {HANDLE_Z}" size="0.0175 0.005 0.005" mass="0.01" rgba="0.2 0.2 0.2 1"/>
        <geom class="object" type="box" pos="0.1075 -0.035 {HANDLE_Z}" size="0.0175 0.005 0.005" mass="0.01" rgba="0.2 0.2 0.2 1"/>
        <geom name="handle" class="object" type="cylinder" fromto="{HANDLE_X} -0.045 {HANDLE_Z} {HANDLE_X} 0.045 {HANDLE_Z}" size="0.007" mass="0.02" rgba="0.2 0.2 0.2 1"/>
      </body>
    </body>"""
    # The drawer slides inside the world-welded cabinet: their contacts are not filtered by default.
    extra_xml = '<contact><exclude body1="cabinet" body2="drawer"/></contact>'

    places_xy = places_yaw = False  # the cabinet has its own placement: in front of the robot, facing it

    def reset(self, scene, rng):
        # Cabinet front roughly facing the robot (drawer pulls towards the base), +-30 deg of yaw.
        self.center = np.array([rng.uniform(0.55, 0.62), rng.uniform(-0.08, 0.08)])
        self.yaw = np.pi + rng.uniform(-np.pi / 6, np.pi / 6)
        self.direction = np.array([np.cos(self.yaw), np.sin(self.yaw)])
        set_fixed_body(scene, "cabinet", np.r_[self.center, 0.0], self.yaw)
        self._adr = scene.model.joint("drawer_joint").qposadr[0]

    def opening(self, scene) -> float:
        return float(scene.data.qpos[self._adr])

    def is_success(self, scene) -> bool:
        return self.opening(scene) > self.open_distance

    def outcome(self, scene) -> dict[str, float]:
        return {"opening": self.opening(scene)}

    def keyframes(self, scene, start_yaw):
        d = self.direction
        handle = self.center + HANDLE_X * d
        pulled = handle + self.pull * d
        # Fingers close along the pull direction (TCP y parallel to d): yaw = heading + 90 deg, mod 180.
        yaw = self.nearest_keyframe_yaw(float(np.arctan2(d[1], d[0])) + np.pi / 2, start_yaw)
        return [
            Keyframe((*handle, 0.16), yaw, 0.0, "above", speed=0.035, pause=1),
            Keyframe((*handle, 0.16), yaw, 0.5, "half_open", pause=3),
            Keyframe((*handle, HANDLE_Z), yaw, 0.5, "grasp", speed=0.02, pause=2),
            Keyframe((*handle, HANDLE_Z), yaw, 1.0, "close", pause=4),
            Keyframe((*pulled, HANDLE_Z), yaw, 1.0, "pull", speed=0.015, pause=3),
        ]

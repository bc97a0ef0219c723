"""Task interface and placement helpers.

A task adds bodies to the scene (``objects_xml``), randomizes them in ``reset`` (positions inside
``constants.SPAWN_MIN/MAX``, random yaw), says whether the episode is solved (``is_success``) and scripts an
expert (``make_expert``). Tasks hold the per-episode state (object poses drawn at reset, latched events).
"""

from __future__ import annotations

import numpy as np

from lerobot_hep.sim import constants as C
from lerobot_hep.sim._mujoco import mujoco
from lerobot_hep.sim.expert import WaypointExpert
from lerobot_hep.sim.transforms import wrap_angle, yaw_of

BLOCK_HALF = 0.0225  # 45 mm cubes: graspable by the 85 mm stroke, visible in a 1024-point cloud


def yaw_quat(yaw: float) -> np.ndarray:
    """MuJoCo quaternion (w, x, y, z) of a rotation by ``yaw`` about z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def block_xml(name: str, rgba: str, half: float = BLOCK_HALF, mass: float = 0.08) -> str:
    return (f'<body name="{name}" pos="0.5 0 {half}"><freejoint name="{name}_joint"/>'
            f'<geom name="{name}_geom" class="object" type="box" size="{half} {half} {half}" mass="{mass}" '
            f'rgba="{rgba}"/></body>')


def set_free_body(scene, joint: str, pos, yaw: float) -> None:
    """Place a free-jointed body at ``pos`` (3,) with ``yaw``, at rest."""
    j = scene.model.joint(joint)
    adr, dof = j.qposadr[0], j.dofadr[0]
    scene.data.qpos[adr:adr + 3] = pos
    scene.data.qpos[adr + 3:adr + 7] = yaw_quat(yaw)
    scene.data.qvel[dof:dof + 6] = 0.0


def set_fixed_body(scene, body: str, pos, yaw: float) -> None:
    """Move a body welded to the world (no joint) by editing the model; call before ``mj_forward``."""
    b = scene.model.body(body).id
    scene.model.body_pos[b] = pos
    scene.model.body_quat[b] = yaw_quat(yaw)


def free_body_pose(scene, joint: str) -> tuple[np.ndarray, np.ndarray]:
    """``(pos (3,), rot (3, 3))`` of a free-jointed body."""
    adr = scene.model.joint(joint).qposadr[0]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, scene.data.qpos[adr + 3:adr + 7])
    return scene.data.qpos[adr:adr + 3].copy(), rot.reshape(3, 3)


def sample_xy(rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
    lo = np.array(C.SPAWN_MIN) + margin
    hi = np.array(C.SPAWN_MAX) - margin
    return rng.uniform(lo, hi)


def grasp_yaw(object_yaw: float, current_yaw: float, period: float) -> float:
    """The grasp yaw equivalent to ``object_yaw`` (mod ``period``, the object's symmetry) nearest ``current_yaw``."""
    return current_yaw + wrap_angle(object_yaw - current_yaw, period)


class Task:
    """Base class. Subclasses set ``name``, ``description``, ``max_steps``, ``objects_xml`` and implement
    ``reset``, ``is_success`` and ``keyframes``."""

    name: str = ""
    description: str = ""
    max_steps: int = 100
    objects_xml: str = ""
    extra_xml: str = ""  # top-level MJCF sections (contact excludes, equality constraints, ...)

    def reset(self, scene, rng: np.random.Generator) -> None:
        """Randomize the objects (called by ``UR5eScene.reset`` before ``mj_forward``)."""

    def after_step(self, scene) -> None:
        """Hook after every control step (and after reset), e.g. to latch events."""

    def is_success(self, scene) -> bool:
        raise NotImplementedError

    def keyframes(self, scene, start_yaw: float) -> list:
        """The expert's script as :class:`lerobot_hep.sim.expert.Keyframe` list (object poses from ``reset``)."""
        raise NotImplementedError

    def make_expert(self, scene) -> WaypointExpert:
        """An open-loop scripted expert for the current episode (call right after ``scene.reset``)."""
        pos, rot = scene.ee_pose()
        yaw = yaw_of(rot)
        return WaypointExpert(pos, yaw, scene.ee_target[2], self.keyframes(scene, yaw))  # commanded, not measured, gripper

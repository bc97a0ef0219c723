"""Task interface and placement helpers.

A task adds bodies to the scene (``objects_xml``), randomizes them in ``reset`` (positions inside
``constants.SPAWN_MIN/MAX``, random yaw), says whether the episode is solved (``is_success``) and scripts an
expert (``make_expert``). Tasks hold the per-episode state (object poses drawn at reset, latched events).
"""

from __future__ import annotations

import numpy as np

from lerobot_hep.envs.headless_mujoco import mujoco
from lerobot_hep.policy.geometry import wrap_angle
from lerobot_hep.sim import constants as C
from lerobot_hep.sim.expert import WaypointExpert
from lerobot_hep.sim.transforms import yaw_of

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


class Task:
    """Base class. Subclasses set ``name``, ``description``, ``max_steps``, ``objects_xml`` and implement
    ``reset``, ``is_success``, ``outcome`` and ``keyframes``."""

    name: str = ""
    description: str = ""
    max_steps: int = 100
    objects_xml: str = ""
    extra_xml: str = ""  # top-level MJCF sections (contact excludes, equality constraints, ...)
    places_xy: bool = True  # objects are placed with sample_xy (False: the task uses its own placement)
    places_yaw: bool = True  # objects get a free yaw from sample_yaw (False: no yaw, or a fixed facing)
    # m > 0: the keyframes' yaw is set by the scene only modulo 360/m degrees (the symmetry of what the gripper grasps
    # or pushes, and of its two fingers) and the script takes the yaw nearest the current one; 0: the keyframes keep
    # the start yaw. The value to train HEP with ``--policy.keypose_yaw_symmetry`` on the task.
    keypose_yaw_symmetry: int = 0

    def __init__(self) -> None:
        # Placement ranges; ``restrict`` narrows them for the generalization experiments (train on a part of
        # the range, evaluate on all of it). The defaults reproduce the suite's usual draws exactly.
        self.xy_region = (np.array(C.SPAWN_MIN), np.array(C.SPAWN_MAX))
        self.yaw_range = (-np.pi, np.pi)

    def restrict(self, xy_region=None, yaw_range=None) -> None:
        """Narrow object placement to ``xy_region`` ``((x_min, y_min), (x_max, y_max))`` metres and/or
        ``yaw_range`` ``(lo, hi)`` radians; both must lie inside the task's full ranges."""
        if xy_region is not None:
            if not self.places_xy:
                raise ValueError(f"task {self.name!r} does not place objects in the spawn box: no spawn region")
            lo, hi = (np.asarray(v, dtype=float) for v in xy_region)
            full_lo, full_hi = self.xy_region
            if lo.shape != (2,) or hi.shape != (2,) or np.any(lo >= hi) or np.any(lo < full_lo - 1e-9) \
                    or np.any(hi > full_hi + 1e-9):
                raise ValueError(f"spawn region {lo.tolist()}..{hi.tolist()} must be a non-empty box inside "
                                 f"{full_lo.tolist()}..{full_hi.tolist()}")
            self.xy_region = (lo, hi)
        if yaw_range is not None:
            if not self.places_yaw:
                raise ValueError(f"task {self.name!r} has no object with a free yaw: no yaw range")
            lo, hi = (float(v) for v in yaw_range)
            if not -np.pi - 1e-9 <= lo < hi <= np.pi + 1e-9:
                raise ValueError(f"yaw range ({np.rad2deg(lo):.1f}, {np.rad2deg(hi):.1f}) degrees must satisfy "
                                 "-180 <= lo < hi <= 180")
            self.yaw_range = (lo, hi)

    def sample_xy(self, rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
        """An object position ``(2,)`` uniform in the spawn region shrunk by ``margin``."""
        lo, hi = self.xy_region
        return rng.uniform(lo + margin, hi - margin)

    def sample_yaw(self, rng: np.random.Generator, size: int | None = None):
        """Object yaw(s) uniform in ``yaw_range``."""
        return rng.uniform(*self.yaw_range, size=size)

    def reset(self, scene, rng: np.random.Generator) -> None:
        """Randomize the objects (called by ``UR5eScene.reset`` before ``mj_forward``)."""

    def after_step(self, scene) -> None:
        """Hook after every control step (and after reset), e.g. to latch events."""

    def is_success(self, scene) -> bool:
        raise NotImplementedError

    def outcome(self, scene) -> dict[str, float]:
        """The quantities :meth:`is_success` judges, by name (metres unless named otherwise): what a failed episode
        missed by, e.g. how far the block stopped from the goal."""
        raise NotImplementedError

    def nearest_keyframe_yaw(self, yaw: float, current_yaw: float) -> float:
        """The yaw equivalent to ``yaw`` modulo the task's symmetry (``360 / keypose_yaw_symmetry`` degrees) nearest
        ``current_yaw``: the least turn that lines the gripper up (radians)."""
        if self.keypose_yaw_symmetry <= 0:
            raise ValueError(f"task {self.name!r} keeps the start yaw (keypose_yaw_symmetry=0): no yaw to line up")
        return current_yaw + wrap_angle(yaw - current_yaw, 2 * np.pi / self.keypose_yaw_symmetry)

    def keyframes(self, scene, start_yaw: float) -> list:
        """The expert's script as :class:`lerobot_hep.sim.expert.Keyframe` list (object poses from ``reset``)."""
        raise NotImplementedError

    def make_expert(self, scene) -> WaypointExpert:
        """An open-loop scripted expert for the current episode (call right after ``scene.reset``)."""
        pos, rot = scene.ee_pose()
        yaw = yaw_of(rot)
        # the commanded gripper, not the measured one
        return WaypointExpert(pos, yaw, scene.ee_target[2], self.keyframes(scene, yaw))

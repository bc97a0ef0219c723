"""The UR5e tabletop scene: physics, 10 Hz end-effector control by DLS IK, RGB-D cameras.

This is the thin scene API shared with the real-robot stand-ins (same method names and frames):
``reset(seed)``, ``ee_pose()``, ``gripper_position()``, ``joint_positions()``, ``set_ee_target(pos, rot,
gripper)``, ``step_control()``, ``cameras``, ``render_rgbd(camera)``, ``camera_intrinsics(camera)``,
``camera_to_base(camera)``. All poses are in the robot-base frame (metres); camera poses use OpenCV axes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_hep.envs.headless_mujoco import RendererCache, mujoco
from lerobot_hep.policy.geometry import project_to_so3
from lerobot_hep.sim import constants as C
from lerobot_hep.sim.ik import DLSIK
from lerobot_hep.sim.transforms import tool_down

ASSET_DIR = Path(__file__).parent / "assets"
SCENE_XML = ASSET_DIR / "ur5e_scene.xml"


def build_model_xml(objects_xml: str = "", extra_xml: str = "") -> str:
    """The scene MJCF with ``objects_xml`` (the task's bodies) inserted into the world body and ``extra_xml``
    (top-level sections, e.g. ``<contact>`` excludes) before ``</mujoco>``."""
    xml = SCENE_XML.read_text().replace("<!-- TASK_OBJECTS -->", objects_xml)
    return xml.replace("<!-- TASK_EXTRA -->", extra_xml)


class UR5eScene:
    """MuJoCo UR5e + parallel gripper on a table, with a task's objects.

    Args:
        task: a :class:`lerobot_hep.sim.tasks.Task` (its ``objects_xml`` is added to the model; ``reset`` lets it
            randomize the objects), or None for the bare robot.
        image_size: (H, W) of ``render_rgbd``.
        cameras: names of the cameras used for point clouds (subset of ``constants.CAMERAS``).
    """

    def __init__(self, task=None, image_size: tuple[int, int] = C.DEFAULT_IMAGE_SIZE, cameras=C.CAMERAS):
        self.task = task
        xml = build_model_xml(task.objects_xml, task.extra_xml) if task is not None else build_model_xml()
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.cameras = tuple(cameras)
        for cam in self.cameras:
            self.model.camera(cam)  # KeyError early for a wrong name
        self.ik = DLSIK(self.model, "tcp", C.ARM_JOINTS)
        m = self.model
        self._arm_qpos = np.array([m.joint(j).qposadr[0] for j in C.ARM_JOINTS])
        self._arm_dof = np.array([m.joint(j).dofadr[0] for j in C.ARM_JOINTS])
        self._finger_qpos = np.array([m.joint(j).qposadr[0] for j in ("left_finger", "right_finger")])
        self._arm_act = np.array([m.actuator(j).id for j in C.ARM_JOINTS])
        self._finger_act = np.array([m.actuator(j).id for j in ("left_finger", "right_finger")])
        self._tcp = m.site("tcp").id
        self._renderers = RendererCache(self.model)
        self._safe_min, self._safe_max = np.array(C.SAFE_MIN), np.array(C.SAFE_MAX)
        self.rng = np.random.default_rng(0)
        self.home_q = self._solve_home()
        self.reset(0)

    # ------------------------------------------------------------------ state
    def _solve_home(self) -> np.ndarray:
        q, ep, er = self.ik.solve(np.array(C.HOME_JOINTS), np.array(C.HOME_EE_POS), tool_down(0.0))
        assert ep < 1e-3 and er < 1e-2, "home pose unreachable: check the MJCF"
        return q

    def reset(self, seed: int | None = None) -> None:
        """Arm to the home pose (TCP at ``HOME_EE_POS``, pointing down), gripper open, task objects randomized."""
        self.rng = np.random.default_rng(seed)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._arm_qpos] = self.home_q
        self._q_cmd = self.home_q.copy()
        self._q_target = self.home_q.copy()
        self._g_cmd = 0.0
        self._g_target = 0.0
        self.data.ctrl[self._arm_act] = self.home_q
        self.data.ctrl[self._finger_act] = 0.0
        if self.task is not None:
            self.task.reset(self, self.rng)
        mujoco.mj_forward(self.model, self.data)
        pos, rot = self.ee_pose()
        self.ee_target = (pos, rot, 0.0)
        for _ in range(C.SUBSTEPS // 2):  # let objects settle on the table
            mujoco.mj_step(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        if self.task is not None:
            self.task.after_step(self)

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Current TCP pose: ``(pos (3,), rot (3, 3))`` in the base frame."""
        return self.data.site_xpos[self._tcp].copy(), self.data.site_xmat[self._tcp].reshape(3, 3).copy()

    def gripper_position(self) -> float:
        """Measured closing in [0, 1] (0 = 85 mm open, 1 = pads touching); a grasped 45 mm block reads ~0.47."""
        return float(np.clip(self.data.qpos[self._finger_qpos].mean() / C.FINGER_TRAVEL, 0.0, 1.0))

    def joint_positions(self) -> np.ndarray:
        """Arm joint angles (6,) radians, UR order (base .. wrist 3)."""
        return self.data.qpos[self._arm_qpos].copy()

    # ---------------------------------------------------------------- control
    def set_ee_target(self, pos, rot, gripper: float) -> None:
        """Command an absolute TCP pose (base frame) and gripper closing (0 open .. 1 closed) for the next period.

        The position is clamped to ``constants.SAFE_MIN/MAX``, the rotation projected to SO(3), NaNs ignored
        (the previous target is kept). IK starts from the last joint command, so the arm moves continuously; the
        joint change per period is capped at ``MAX_JOINT_STEP`` and joint limits are respected.
        """
        pos = np.asarray(pos, dtype=np.float64).reshape(3)
        rot = np.asarray(rot, dtype=np.float64).reshape(3, 3)
        gripper = float(gripper)
        if not (np.isfinite(pos).all() and np.isfinite(rot).all() and np.isfinite(gripper)):
            return
        pos = np.clip(pos, self._safe_min, self._safe_max)
        rot = project_to_so3(rot)
        gripper = float(np.clip(gripper, 0.0, 1.0))
        self.ee_target = (pos, rot, gripper)
        q, _, _ = self.ik.solve(self._q_cmd, pos, rot)
        dq = q - self._q_cmd
        scale = np.abs(dq).max() / C.MAX_JOINT_STEP
        if scale > 1.0:
            dq /= scale
        self._q_target = self._q_cmd + dq
        self._g_target = gripper

    def step_control(self) -> None:
        """Advance one control period (0.1 s).

        Joint and finger set-points ramp linearly to their targets over the first half of the period (smooth, no
        step input to the servos) and hold for the second half, so the arm has settled on the target at the end.
        """
        q0, q1 = self._q_cmd, self._q_target
        g0 = self._g_cmd
        g1 = g0 + float(np.clip(self._g_target - g0, -C.GRIPPER_SLEW_PER_STEP, C.GRIPPER_SLEW_PER_STEP))
        n = C.SUBSTEPS
        for k in range(n):
            a = min(1.0, 2.0 * (k + 1) / n)
            self.data.ctrl[self._arm_act] = q0 + a * (q1 - q0)
            self.data.ctrl[self._finger_act] = C.FINGER_TRAVEL * (g0 + a * (g1 - g0))
            mujoco.mj_step(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        self._q_cmd, self._g_cmd = q1.copy(), g1
        if self.task is not None:
            self.task.after_step(self)

    # ---------------------------------------------------------------- cameras
    def render_rgbd(self, camera: str, image_size: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """RGB (H, W, 3) uint8 and metric planar depth (H, W) float32 from a fixed camera (row 0 = top)."""
        return self._renderers.rgbd(self.data, camera, image_size or self.image_size)

    def render_rgb(self, camera: str, image_size: tuple[int, int] | None = None) -> np.ndarray:
        """RGB only (H, W, 3) uint8 (for videos)."""
        return self._renderers.rgb(self.data, camera, image_size or self.image_size)

    def camera_intrinsics(self, camera: str, image_size: tuple[int, int] | None = None) -> np.ndarray:
        """Pinhole ``K`` (3, 3) for ``render_rgbd`` images of this camera."""
        from lerobot_hep.pointcloud import mujoco_camera_intrinsics

        h, w = image_size or self.image_size
        return mujoco_camera_intrinsics(self.model, camera, h, w)

    def camera_to_base(self, camera: str) -> np.ndarray:
        """(4, 4) transform from OpenCV camera axes (x right, y down, z forward) to the base frame."""
        from lerobot_hep.pointcloud import mujoco_camera_to_world

        return mujoco_camera_to_world(self.model, self.data, camera)  # the robot base is the world origin

    def rgbd_frames(self, cameras=None, depth_noise: bool = False, generator=None) -> list:
        """``RGBDFrame`` per camera (optionally with D455-like depth noise and holes)."""
        from lerobot_hep.pointcloud import RGBDFrame, add_depth_noise

        frames = []
        for cam in cameras or self.cameras:
            rgb, depth = self.render_rgbd(cam)
            if depth_noise:
                depth = add_depth_noise(depth, generator).numpy()
            frames.append(RGBDFrame(rgb, depth, self.camera_intrinsics(cam), self.camera_to_base(cam)))
        return frames

    def point_cloud(self, num_points: int = 1024, generator=None, method: str = "fps", cameras=None,
                    depth_noise: bool = False) -> np.ndarray:
        """Fused workspace cloud (num_points, 6) float32 ``[xyz, rgb 0..1]`` from ``cameras`` (default: all)."""
        from lerobot_hep.pointcloud import fuse_point_cloud

        frames = self.rgbd_frames(cameras, depth_noise, generator)
        return fuse_point_cloud(frames, C.WORKSPACE_MIN, C.WORKSPACE_MAX, num_points, generator, method).numpy()

    def close(self) -> None:
        """Free the GL contexts (they are also freed at interpreter exit)."""
        self._renderers.close()

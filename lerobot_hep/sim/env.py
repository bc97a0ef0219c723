"""Gymnasium env for one task of the UR5e suite (imports mujoco; build it through gym.make or directly).

The observation, seeding and episode rules are :class:`lerobot_hep.envs.base.PointCloudEnv`'s. Here:
``point_cloud`` (N, 6) is fused from the RGB-D cameras in the robot-base frame; ``agent_pos`` (10,) is the current
TCP pose + measured gripper (pose10). Action: (10,) pose10 absolute TCP target + gripper command (0 open .. 1
closed), robot-base frame. Reward 1 on success (sparse); control at 10 Hz; episodes truncate at the task's
``max_steps`` by default.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from lerobot_hep.envs.base import PointCloudEnv
from lerobot_hep.policy.geometry import POSE10_NAMES, from_pose10, to_pose10
from lerobot_hep.sim import constants as C
from lerobot_hep.sim.registration import TASK_NAMES
from lerobot_hep.sim.scene import UR5eScene
from lerobot_hep.sim.tasks import TASKS, make_task


class HEPSimEnv(PointCloudEnv):
    """One task of the suite as a gymnasium env.

    Args:
        task: task name (``lerobot_hep.sim.registration.TASK_NAMES``).
        spawn_region: ``(x_min, y_min, x_max, y_max)`` metres: objects are placed only there (default: the whole
            spawn box). With ``object_yaw_range`` (degrees), the restricted training distributions of the
            generalization experiments; see :meth:`lerobot_hep.sim.tasks.base.Task.restrict`.
        **options: :class:`PointCloudEnv`'s (``num_points``, ``cameras``, ``pixel_cameras``, ``episode_length``,
            ``depth_noise``, ...).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": C.CONTROL_HZ}
    NAME = "hep_sim"
    TASK_NAMES = TASK_NAMES
    STATE_NAMES = ACTION_NAMES = POSE10_NAMES
    ROBOT_TYPE = "ur5e"
    WORKSPACE_MIN, WORKSPACE_MAX = C.WORKSPACE_MIN, C.WORKSPACE_MAX
    ALL_CAMERAS = CAMERAS = C.CAMERAS
    PIXEL_CAMERAS = C.PIXEL_CAMERAS
    IMAGE_SIZE = C.DEFAULT_IMAGE_SIZE

    @staticmethod
    def describe(task: str) -> str:
        return TASKS[task].description

    def __init__(self, task: str = "pick_lift", spawn_region: tuple[float, float, float, float] | None = None,
                 object_yaw_range: tuple[float, float] | None = None, **options):
        self._restriction = (spawn_region, object_yaw_range)
        super().__init__(task, **options)

    def _build_world(self) -> None:
        self._task = make_task(self.task, *self._restriction)
        self.scene = UR5eScene(self._task, self.image_size, self.cameras)

    @property
    def default_episode_length(self) -> int:
        return self._task.max_steps

    def _reset_world(self, seed: int) -> bool:
        self.scene.reset(seed)
        return self._task.is_success(self.scene)

    def _apply_action(self, action) -> tuple[float, bool]:
        pos, rot, grip = from_pose10(np.asarray(action, dtype=np.float64).reshape(10))
        self.scene.set_ee_target(pos, rot, grip)
        self.scene.step_control()
        success = self._task.is_success(self.scene)
        return float(success), success

    def close(self):
        self.scene.close()

    def state_vector(self) -> np.ndarray:
        """Current TCP pose + measured gripper, pose10 (10,) float32."""
        pos, rot = self.scene.ee_pose()
        v = to_pose10(pos, rot, self.scene.gripper_position(), np.float32)
        v[3:9] = np.clip(v[3:9], -1.0, 1.0)
        return v

    def rgbd_frames(self) -> list:
        return self.scene.rgbd_frames(self.cameras, self.depth_noise, self._generator)

    def _render_rgb(self, camera: str, size: tuple[int, int]) -> np.ndarray:
        return self.scene.render_rgb(camera, size)

    def _state_space(self) -> spaces.Box:
        return spaces.Box(np.array([-2, -2, -2, *([-1] * 6), 0], dtype=np.float32),
                          np.array([2, 2, 2, *([1] * 6), 1], dtype=np.float32), dtype=np.float32)

    def _action_space(self) -> spaces.Box:
        # The scene clamps TCP targets into SAFE_MIN/MAX; rotation entries of pose10 lie in [-1, 1].
        low = np.array([*C.SAFE_MIN, *([-1.0] * 6), 0.0], dtype=np.float32)
        high = np.array([*C.SAFE_MAX, *([1.0] * 6), 1.0], dtype=np.float32)
        return spaces.Box(low, high, dtype=np.float32)

    def outcome(self) -> dict[str, float]:
        """What the task's success test measures, now (e.g. ``block_to_goal`` in metres): see ``Task.outcome``."""
        return self._task.outcome(self.scene)

    def make_expert(self):
        """Scripted expert for the current episode (call right after ``reset``); ``expert.act()`` -> action."""
        return self._task.make_expert(self.scene)

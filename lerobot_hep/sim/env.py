"""Gymnasium env for one task of the UR5e suite (imports mujoco; build it through gym.make or directly).

Observation (dict):
    ``point_cloud`` (N, 6) float32 ``[xyz, rgb 0..1]`` fused from the RGB-D cameras, cropped to the workspace,
    farthest-point sampled; ``agent_pos`` (10,) float32 current TCP pose + measured gripper (pose10);
    ``pixels`` dict ``{camera: (H, W, 3) uint8}`` (lerobot maps it to ``observation.images.<camera>``).
Action: (10,) pose10 absolute TCP target + gripper command (0 open .. 1 closed), robot-base frame.
Reward 1 on success (sparse); ``info["is_success"]``; terminates on success (``terminate_on_success``) and
truncates at ``_max_episode_steps`` control steps (10 Hz).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from lerobot_hep.pointcloud import camera_names
from lerobot_hep.policy.geometry import POSE10_NAMES, from_pose10, to_pose10
from lerobot_hep.sim import constants as C
from lerobot_hep.sim.scene import UR5eScene
from lerobot_hep.sim.tasks import make_task


def action_space() -> spaces.Box:
    low = np.array([*C.SAFE_MIN, *([-1.0] * 6), 0.0], dtype=np.float32)
    high = np.array([*C.SAFE_MAX, *([1.0] * 6), 1.0], dtype=np.float32)
    return spaces.Box(low, high, dtype=np.float32)


class HEPSimEnv(gym.Env):
    """One task of the suite as a gymnasium env.

    Args:
        task: task name (``lerobot_hep.sim.registration.TASK_NAMES``).
        num_points: N of the point cloud.
        observation_height, observation_width: RGB-D camera resolution (also the ``pixels`` size).
        cameras: cameras fused into the cloud (names or comma-separated string).
        pixel_cameras: cameras returned under ``pixels`` (empty: no ``pixels`` key).
        episode_length: control steps before truncation (default: the task's ``max_steps``).
        depth_noise: D455-like depth noise and holes before back-projection.
        sampling: ``"fps"`` or ``"random"`` point sampling.
        terminate_on_success: end the episode at the first success.
        render_mode: ``"rgb_array"``; ``render()`` returns the first pixel camera at ``visualization_*`` size.
        spawn_region: ``(x_min, y_min, x_max, y_max)`` metres: objects are placed only there (default: the whole
            spawn box). With ``object_yaw_range`` (degrees), the restricted training distributions of the
            generalization experiments; see :meth:`lerobot_hep.sim.tasks.base.Task.restrict`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": C.CONTROL_HZ}
    STATE_NAMES = ACTION_NAMES = POSE10_NAMES  # dataset feature names (lerobot_hep.sim.generate)
    ROBOT_TYPE = "ur5e"

    @staticmethod
    def describe(task: str) -> str:
        """Language description of ``task`` (the dataset's task string)."""
        from lerobot_hep.sim.tasks import TASKS

        return TASKS[task].description

    def __init__(self, task: str = "pick_lift", num_points: int = 1024,
                 observation_height: int = C.DEFAULT_IMAGE_SIZE[0], observation_width: int = C.DEFAULT_IMAGE_SIZE[1],
                 cameras=C.CAMERAS, pixel_cameras=("front",),
                 episode_length: int | None = None, depth_noise: bool = False, sampling: str = "fps",
                 terminate_on_success: bool = True, render_mode: str | None = "rgb_array",
                 visualization_height: int = 240, visualization_width: int = 320,
                 spawn_region: tuple[float, float, float, float] | None = None,
                 object_yaw_range: tuple[float, float] | None = None):
        self._task = make_task(task, spawn_region, object_yaw_range)
        self.task = task
        self.task_description = self._task.description
        self.num_points = int(num_points)
        self.cameras = camera_names(cameras)
        self.pixel_cameras = camera_names(pixel_cameras)
        self.image_size = (int(observation_height), int(observation_width))
        self.visualization_size = (int(visualization_height), int(visualization_width))
        self._max_episode_steps = int(episode_length or self._task.max_steps)
        self.depth_noise, self.sampling = bool(depth_noise), sampling
        self.terminate_on_success = terminate_on_success
        self.render_mode = render_mode
        self.scene = UR5eScene(self._task, self.image_size, self.cameras or C.CAMERAS)

        obs = {
            "point_cloud": spaces.Box(
                np.array([*C.WORKSPACE_MIN, 0, 0, 0], dtype=np.float32) * np.ones((self.num_points, 1), np.float32),
                np.array([*C.WORKSPACE_MAX, 1, 1, 1], dtype=np.float32) * np.ones((self.num_points, 1), np.float32),
                dtype=np.float32,
            ),
            "agent_pos": spaces.Box(
                np.array([-2, -2, -2, *([-1] * 6), 0], dtype=np.float32),
                np.array([2, 2, 2, *([1] * 6), 1], dtype=np.float32),
                dtype=np.float32,
            ),
        }
        if self.pixel_cameras:
            h, w = self.image_size
            obs["pixels"] = spaces.Dict(
                {c: spaces.Box(0, 255, (h, w, 3), dtype=np.uint8) for c in self.pixel_cameras}
            )
        self.observation_space = spaces.Dict(obs)
        self.action_space = action_space()
        self._step = 0
        self.episode_seed: int | None = None
        self._generator = torch.Generator()
        self.success = False

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        # An explicit seed fixes the episode exactly (dataset ``episode_seed`` replays with reset(seed=...)).
        self.episode_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        self._generator.manual_seed(self.episode_seed)
        self.scene.reset(self.episode_seed)
        self._step = 0
        self.success = self._task.is_success(self.scene)
        return self._observation(), self._info()

    def step(self, action):
        pos, rot, grip = from_pose10(np.asarray(action, dtype=np.float64).reshape(10))
        self.scene.set_ee_target(pos, rot, grip)
        self.scene.step_control()
        self._step += 1
        self.success = self._task.is_success(self.scene)
        terminated = bool(self.success and self.terminate_on_success)
        truncated = self._step >= self._max_episode_steps
        return self._observation(), float(self.success), terminated, truncated, self._info()

    def render(self):
        cam = self.pixel_cameras[0] if self.pixel_cameras else "front"
        return self.scene.render_rgb(cam, self.visualization_size)

    def close(self):
        self.scene.close()

    # ------------------------------------------------------------------ helpers
    def state_vector(self) -> np.ndarray:
        """Current TCP pose + measured gripper, pose10 (10,) float32."""
        pos, rot = self.scene.ee_pose()
        v = to_pose10(pos, rot, self.scene.gripper_position(), np.float32)
        v[3:9] = np.clip(v[3:9], -1.0, 1.0)
        return v

    def _observation(self) -> dict:
        frames = self.scene.rgbd_frames(self.cameras, self.depth_noise, self._generator)
        from lerobot_hep.pointcloud import fuse_point_cloud

        cloud = fuse_point_cloud(frames, C.WORKSPACE_MIN, C.WORKSPACE_MAX, self.num_points, self._generator,
                                 self.sampling).numpy()
        obs = {"point_cloud": cloud, "agent_pos": self.state_vector()}
        if self.pixel_cameras:
            rgb = {cam: f.rgb for cam, f in zip(self.cameras, frames, strict=True)}
            obs["pixels"] = {c: rgb[c] if c in rgb else self.scene.render_rgb(c) for c in self.pixel_cameras}
        return obs

    def _info(self) -> dict:
        return {"is_success": bool(self.success), "episode_seed": self.episode_seed}

    def make_expert(self):
        """Scripted expert for the current episode (call right after ``reset``); ``expert.act()`` -> action."""
        return self._task.make_expert(self.scene)

"""The gymnasium env every point-cloud suite builds on: one task seen as a fused, coloured point cloud.

Observation (dict):
    ``point_cloud`` (N, 6) float32 ``[xyz, rgb 0..1]``: the RGB-D renders of ``cameras`` back-projected, fused,
    cropped to the suite's ``WORKSPACE_MIN/MAX`` and subsampled (farthest-point or random) to N points;
    ``agent_pos`` (D,) float32: the robot state in the suite's layout (``STATE_NAMES``);
    ``pixels`` ``{camera: (H, W, 3) uint8}`` for ``pixel_cameras`` (lerobot maps it to ``observation.images.<cam>``).
Action (D,): an absolute target in the suite's layout (``ACTION_NAMES``).
``info["is_success"]`` and ``info["episode_seed"]``; the episode terminates on success (``terminate_on_success``)
and truncates after ``_max_episode_steps`` steps. ``reset(seed=s)`` fixes the episode exactly (a dataset's
``episode_seed`` replays it), including the depth noise.

A suite subclasses :class:`PointCloudEnv` with its constants (class attributes) and the hooks that touch its
world: ``_build_world``, ``_reset_world``, ``_apply_action``, ``rgbd_frames``, ``_render_rgb``, ``state_vector``,
``_state_space``, ``_action_space`` and ``make_expert``.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from lerobot_hep.envs.expert import Expert
from lerobot_hep.pointcloud import RGBDFrame, camera_names, fuse_point_cloud

SAMPLING_METHODS = ("fps", "random")


class PointCloudEnv(gym.Env):
    """One task of a suite as a gymnasium env; see the module doc.

    Args:
        task: one of the suite's ``TASK_NAMES``.
        num_points: N of the point cloud.
        observation_height, observation_width: RGB-D render size, also the ``pixels`` size (default:
            ``IMAGE_SIZE``).
        cameras: cameras fused into the cloud (names or a comma-separated string; default ``CAMERAS``).
        pixel_cameras: cameras returned under ``pixels`` (default ``PIXEL_CAMERAS``; empty: no ``pixels`` key).
        episode_length: steps before truncation (default: the suite's, :attr:`default_episode_length`).
        depth_noise: D455-like depth noise and holes before back-projection (``lerobot_hep.pointcloud``).
        sampling: ``"fps"`` or ``"random"`` point sampling.
        terminate_on_success: end the episode at the first success.
        render_mode: ``"rgb_array"``; ``render()`` returns the first pixel camera (else the first cloud camera) at
            ``visualization_*`` size.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 10}
    NAME: ClassVar[str]  # the suite's env type, prefixed to error messages
    TASK_NAMES: ClassVar[tuple[str, ...]]
    STATE_NAMES: ClassVar[tuple[str, ...]]  # dataset feature names of observation.state
    ACTION_NAMES: ClassVar[tuple[str, ...]]  # dataset feature names of action
    ROBOT_TYPE: ClassVar[str]  # the dataset's robot_type
    WORKSPACE_MIN: ClassVar[tuple[float, float, float]]  # the cloud's crop box (metres, the suite's world frame)
    WORKSPACE_MAX: ClassVar[tuple[float, float, float]]
    ALL_CAMERAS: ClassVar[tuple[str, ...]]  # every camera the scene has
    CAMERAS: ClassVar[tuple[str, ...]]  # fused into the cloud by default
    PIXEL_CAMERAS: ClassVar[tuple[str, ...]]  # returned as images by default
    IMAGE_SIZE: ClassVar[tuple[int, int]] = (120, 160)  # default (H, W) of every camera

    @staticmethod
    def describe(task: str) -> str:
        """Language description of ``task`` (the dataset's task string)."""
        raise NotImplementedError

    def __init__(self, task: str, num_points: int = 1024, observation_height: int | None = None,
                 observation_width: int | None = None, cameras=None, pixel_cameras=None,
                 episode_length: int | None = None, depth_noise: bool = False, sampling: str = "fps",
                 terminate_on_success: bool = True, render_mode: str | None = "rgb_array",
                 visualization_height: int = 240, visualization_width: int = 320):
        if task not in self.TASK_NAMES:
            raise ValueError(f"{self.NAME}: unknown task {task!r}; available: {list(self.TASK_NAMES)}")
        self.task = task
        self.task_description = self.describe(task)
        self.num_points = int(num_points)
        if self.num_points < 1:
            raise ValueError(f"{self.NAME}: num_points must be >= 1, got {num_points}")
        self.cameras = camera_names(self.CAMERAS if cameras is None else cameras)
        self.pixel_cameras = camera_names(self.PIXEL_CAMERAS if pixel_cameras is None else pixel_cameras)
        if not self.cameras:
            raise ValueError(f"{self.NAME}: at least one camera is needed for the point cloud")
        for cam in [*self.cameras, *self.pixel_cameras]:
            if cam not in self.ALL_CAMERAS:
                raise ValueError(f"{self.NAME}: unknown camera {cam!r}; available: {list(self.ALL_CAMERAS)}")
        if sampling not in SAMPLING_METHODS:
            raise ValueError(f"{self.NAME}: sampling must be one of {SAMPLING_METHODS}, got {sampling!r}")
        self.image_size = (int(observation_height or self.IMAGE_SIZE[0]), int(observation_width or self.IMAGE_SIZE[1]))
        self.visualization_size = (int(visualization_height), int(visualization_width))
        self.depth_noise, self.sampling = bool(depth_noise), sampling
        self.terminate_on_success = terminate_on_success
        self.render_mode = render_mode
        self._build_world()
        self._max_episode_steps = int(episode_length or self.default_episode_length)
        if self._max_episode_steps < 1:
            raise ValueError(f"{self.NAME}: episode_length must be >= 1, got {episode_length}")

        n = self.num_points
        cloud_low = np.array([*self.WORKSPACE_MIN, 0, 0, 0], dtype=np.float32)
        cloud_high = np.array([*self.WORKSPACE_MAX, 1, 1, 1], dtype=np.float32)
        obs = {
            "point_cloud": spaces.Box(np.tile(cloud_low, (n, 1)), np.tile(cloud_high, (n, 1)), dtype=np.float32),
            "agent_pos": self._state_space(),
        }
        if self.pixel_cameras:
            h, w = self.image_size
            obs["pixels"] = spaces.Dict({c: spaces.Box(0, 255, (h, w, 3), dtype=np.uint8) for c in self.pixel_cameras})
        self.observation_space = spaces.Dict(obs)
        self.action_space = self._action_space()
        self._step = 0
        self.episode_seed: int | None = None
        self._generator = torch.Generator()  # depth noise and point sampling, reseeded by every reset
        self.success = False

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.episode_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        self._generator.manual_seed(self.episode_seed)
        self.success = self._reset_world(self.episode_seed)
        self._step = 0
        return self._observation(), self._info()

    def step(self, action):
        reward, self.success = self._apply_action(action)
        self._step += 1
        terminated = bool(self.success and self.terminate_on_success)
        truncated = self._step >= self._max_episode_steps
        return self._observation(), float(reward), terminated, truncated, self._info()

    def render(self):
        camera = self.pixel_cameras[0] if self.pixel_cameras else self.cameras[0]
        return self._display(self._render_rgb(camera, self.visualization_size))

    def close(self):
        pass

    # ------------------------------------------------------------------ observation
    def _observation(self) -> dict:
        frames = self.rgbd_frames()
        cloud = fuse_point_cloud(frames, self.WORKSPACE_MIN, self.WORKSPACE_MAX, self.num_points, self._generator,
                                 self.sampling).numpy()
        obs = {"point_cloud": cloud, "agent_pos": self.state_vector()}
        if self.pixel_cameras:
            fused = {cam: frame.rgb for cam, frame in zip(self.cameras, frames, strict=True)}
            obs["pixels"] = {c: self._display(fused[c] if c in fused else self._render_rgb(c, self.image_size))
                             for c in self.pixel_cameras}
        return obs

    def _info(self) -> dict:
        return {"is_success": bool(self.success), "episode_seed": self.episode_seed}

    def _display(self, rgb: np.ndarray) -> np.ndarray:
        """A rendered image (H, W, 3) as it is shown and stored (suites whose cameras render flipped override it)."""
        return rgb

    # ------------------------------------------------------------------ the suite's hooks
    @property
    def default_episode_length(self) -> int:
        """Steps before truncation when ``episode_length`` is not given (available after ``_build_world``)."""
        raise NotImplementedError

    def _build_world(self) -> None:
        """Create the simulation (called once by ``__init__``, after the options are set, before the spaces)."""
        raise NotImplementedError

    def _reset_world(self, seed: int) -> bool:
        """Reset the simulation to the episode of ``seed``; returns whether the task is already solved."""
        raise NotImplementedError

    def _apply_action(self, action) -> tuple[float, bool]:
        """Apply one action and advance one step; returns ``(reward, success)``."""
        raise NotImplementedError

    def rgbd_frames(self) -> list[RGBDFrame]:
        """One ``RGBDFrame`` per cloud camera, in the suite's world frame (with depth noise if enabled)."""
        raise NotImplementedError

    def _render_rgb(self, camera: str, size: tuple[int, int]) -> np.ndarray:
        """RGB (H, W, 3) uint8 of ``camera`` at ``size``, as rendered (before :meth:`_display`)."""
        raise NotImplementedError

    def state_vector(self) -> np.ndarray:
        """``agent_pos`` (D,) float32."""
        raise NotImplementedError

    def _state_space(self) -> spaces.Box:
        raise NotImplementedError

    def _action_space(self) -> spaces.Box:
        raise NotImplementedError

    def make_expert(self) -> Expert:
        """The suite's scripted expert for the current episode (call right after ``reset``)."""
        raise NotImplementedError

"""Gymnasium env: one Meta-World V3 task seen as a coloured point cloud, driven by absolute translation targets.

Observation (dict), the keys of :class:`lerobot_hep.sim.env.HEPSimEnv`:
    ``point_cloud`` (N, 6) float32 ``[xyz (m, Meta-World world frame), rgb 0..1]`` fused from the RGB-D renders of
    ``cameras``, cropped to ``constants.WORKSPACE_MIN/MAX``, farthest-point sampled;
    ``agent_pos`` (4,) float32 ``[hand x, y, z, gripper]`` (Meta-World's hand position, ``obs[0:3]``; gripper
    ``1 - obs[3]``: 0 fully open, ~0.74 closed on nothing, in between on an object);
    ``pixels`` dict ``{camera: (H, W, 3) uint8}`` (rotated by 180 degrees: Meta-World's cameras render upside down).
Action (4,): absolute target ``[x, y, z, gripper]`` (HEP's ``xyz_gripper`` layout; gripper 0 open .. 1 closed).
It becomes Meta-World's delta action ``clip((target - mocap_pos) / action_scale, -1, 1)`` with grip effort
``2 * gripper - 1``: the mocap body (the commanded hand position, which the hand follows through a weld) moves
straight to the target when it is within ``action_scale`` (1 cm) per axis, else 1 cm per axis and step towards it.
Reward: Meta-World's own (dense, 0..10). ``info["is_success"]`` is Meta-World's ``info["success"]``; the episode
terminates on success (``terminate_on_success``) and truncates after ``episode_length`` steps (default 500).
Seeding: ``reset(seed=s)`` draws the task's random object / goal placement with Meta-World's own sampler
(``seeded_rand_vec``) from ``s``, so a seed fixes the episode exactly (the dataset's ``episode_seed`` replays it).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from lerobot_hep.metaworld import constants as C
from lerobot_hep.pointcloud import camera_names


def check_task(task: str) -> str:
    if task not in C.TASKS:
        raise ValueError(f"hep_metaworld: unknown task {task!r}; available: {list(C.TASK_NAMES)}")
    return task


class HEPMetaWorldEnv(gym.Env):
    """One Meta-World V3 task (``constants.TASK_NAMES``) as a gymnasium env; see the module doc.

    Args:
        task: Meta-World task name, e.g. ``"reach-v3"``.
        num_points: N of the point cloud.
        observation_height, observation_width: RGB-D render size (also the ``pixels`` size).
        cameras: cameras fused into the cloud (names or a comma-separated string; ``constants.ALL_CAMERAS``).
        pixel_cameras: cameras returned under ``pixels`` (empty: no ``pixels`` key).
        episode_length: steps before truncation (default 500, Meta-World's ``max_path_length``).
        depth_noise: D455-like depth noise and holes before back-projection (``lerobot_hep.pointcloud``).
        sampling: ``"fps"`` or ``"random"`` point sampling.
        terminate_on_success: end the episode at the first success.
        render_mode: ``"rgb_array"``; ``render()`` returns the first pixel camera at ``visualization_*`` size.
        fast_render: shadows, reflections, skybox and anti-aliasing off (about 10x faster RGB on CPU; the depth
            and so the cloud's geometry are unchanged).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": C.RENDER_FPS}
    STATE_NAMES = ACTION_NAMES = C.STATE_NAMES  # dataset feature names (lerobot_hep.sim.generate)
    ROBOT_TYPE = "sawyer"

    @staticmethod
    def describe(task: str) -> str:
        """Language description of ``task`` (the dataset's task string)."""
        return C.TASKS[check_task(task)]

    def __init__(self, task: str = "reach-v3", num_points: int = 1024, observation_height: int = 120,
                 observation_width: int = 160, cameras=C.CAMERAS, pixel_cameras=C.PIXEL_CAMERAS,
                 episode_length: int | None = None, depth_noise: bool = False, sampling: str = "fps",
                 terminate_on_success: bool = True, render_mode: str | None = "rgb_array",
                 visualization_height: int = 240, visualization_width: int = 320, fast_render: bool = True):
        self.task = check_task(task)
        self.task_description = C.TASKS[task]
        self.num_points = int(num_points)
        self.cameras = camera_names(cameras)
        self.pixel_cameras = camera_names(pixel_cameras)
        if not self.cameras:
            raise ValueError("hep_metaworld: at least one camera is needed for the point cloud")
        for cam in set(self.cameras) | set(self.pixel_cameras):
            if cam not in C.ALL_CAMERAS:
                raise ValueError(f"hep_metaworld: unknown camera {cam!r}; available: {list(C.ALL_CAMERAS)}")
        if sampling not in ("fps", "random"):
            raise ValueError(f"hep_metaworld: sampling must be 'fps' or 'random', got {sampling!r}")
        if self.num_points < 1:
            raise ValueError(f"hep_metaworld: num_points must be >= 1, got {num_points}")
        self.image_size = (int(observation_height), int(observation_width))
        self.visualization_size = (int(visualization_height), int(visualization_width))
        self._max_episode_steps = int(episode_length or C.MAX_EPISODE_STEPS)
        if self._max_episode_steps < 1:
            raise ValueError(f"hep_metaworld: episode_length must be >= 1, got {episode_length}")
        self.depth_noise, self.sampling = bool(depth_noise), sampling
        self.terminate_on_success = terminate_on_success
        self.render_mode = render_mode
        self.fast_render = bool(fast_render)

        from lerobot_hep.sim._mujoco import close_at_exit, mujoco  # MUJOCO_GL before metaworld imports mujoco
        # isort: split

        import metaworld
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS, ML1_args_kwargs

        self._mujoco = mujoco
        self._raw = ALL_V3_ENVIRONMENTS[task]()
        kwargs = dict(ML1_args_kwargs[task]["kwargs"])
        kwargs.pop("task_id", None)
        space = self._raw._random_reset_space
        # Meta-World's own task plumbing (goal visible in its state vector, which its scripted policies read); the
        # placeholder rand_vec is replaced at every reset by one drawn from the episode seed.
        kwargs.update(rand_vec=(space.low + space.high) / 2, env_cls=type(self._raw), partially_observable=False)
        self._raw.set_task(metaworld._encode_task(task, kwargs))
        self._raw.max_path_length = max(self._max_episode_steps, C.MAX_EPISODE_STEPS)  # we truncate ourselves
        self.action_scale = float(self._raw.action_scale)
        if self.fast_render:
            self._raw.model.vis.quality.offsamples = 0  # before any renderer is made
        self._renderers: dict[tuple[int, int], object] = {}
        close_at_exit(self)

        n = self.num_points
        obs = {
            "point_cloud": spaces.Box(
                np.array([*C.WORKSPACE_MIN, 0, 0, 0], dtype=np.float32) * np.ones((n, 1), np.float32),
                np.array([*C.WORKSPACE_MAX, 1, 1, 1], dtype=np.float32) * np.ones((n, 1), np.float32),
                dtype=np.float32,
            ),
            "agent_pos": spaces.Box(np.array([*C.HAND_MIN, 0], dtype=np.float32),
                                    np.array([*C.HAND_MAX, 1], dtype=np.float32), dtype=np.float32),
        }
        if self.pixel_cameras:
            h, w = self.image_size
            obs["pixels"] = spaces.Dict({c: spaces.Box(0, 255, (h, w, 3), dtype=np.uint8) for c in self.pixel_cameras})
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(np.array([*self._raw.mocap_low, 0.0], dtype=np.float32),
                                       np.array([*self._raw.mocap_high, 1.0], dtype=np.float32), dtype=np.float32)
        self._step = 0
        self.episode_seed: int | None = None
        self._generator = torch.Generator()
        self.success = False
        self.raw_observation: np.ndarray | None = None  # Meta-World's 39-D state (its scripted policies read it)

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.episode_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        self._generator.manual_seed(self.episode_seed)
        raw = self._raw
        raw.seed(self.episode_seed)
        raw._freeze_rand_vec, raw.seeded_rand_vec = False, True  # draw placement (with its rejection loops) ...
        self.raw_observation, _ = raw.reset()
        raw._freeze_rand_vec = True  # ... once, from the seed; later internal calls reuse it
        self._step = 0
        self.success = False
        return self._observation(), self._info()

    def step(self, action):
        if self.raw_observation is None:
            raise RuntimeError("hep_metaworld: call reset() before step()")
        delta = self.absolute_to_delta(action)
        self.raw_observation, reward, _, _, info = self._raw.step(delta)
        self._step += 1
        self.success = bool(info["success"])
        terminated = bool(self.success and self.terminate_on_success)
        truncated = self._step >= self._max_episode_steps
        return self._observation(), float(reward), terminated, truncated, self._info()

    def render(self):
        cam = self.pixel_cameras[0] if self.pixel_cameras else self.cameras[0]
        return _upright(self._render(cam, self.visualization_size, depth=False)[0])

    def close(self):
        renderers = getattr(self, "_renderers", {})  # absent when __init__ raised before making it
        for r in renderers.values():
            try:
                r.close()
            except Exception:  # noqa: BLE001  GL already torn down at interpreter exit
                pass
        renderers.clear()

    def __del__(self):
        self.close()

    # ------------------------------------------------------------------ actions
    def absolute_to_delta(self, action) -> np.ndarray:
        """Meta-World's action (4,) in [-1, 1] for an absolute ``[x, y, z, gripper]`` target (see the module doc)."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (4,):
            raise ValueError(f"hep_metaworld: action must have shape (4,) [x, y, z, gripper], got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"hep_metaworld: action must be finite, got {a.tolist()}")
        delta = np.clip((a[:3] - self.mocap_position()) / self.action_scale, -1.0, 1.0)
        return np.array([*delta, 2.0 * np.clip(a[3], 0.0, 1.0) - 1.0], dtype=np.float64)

    def delta_to_absolute(self, delta) -> np.ndarray:
        """Inverse of :meth:`absolute_to_delta` for a Meta-World action in [-1, 1]^4: (4,) float32 target."""
        d = np.clip(np.asarray(delta, dtype=np.float64).reshape(4), -1.0, 1.0)
        target = self.mocap_position() + d[:3] * self.action_scale
        return np.array([*target, (d[3] + 1.0) / 2.0], dtype=np.float32)

    def mocap_position(self) -> np.ndarray:
        """Current commanded hand position (Meta-World's mocap body), (3,) metres."""
        return self._raw.data.mocap_pos[0].copy()

    # ------------------------------------------------------------------ observation
    def state_vector(self) -> np.ndarray:
        """``[hand x, y, z, gripper closing]`` (4,) float32."""
        o = self.raw_observation
        return np.array([o[0], o[1], o[2], np.clip(1.0 - o[3], 0.0, 1.0)], dtype=np.float32)

    def _renderer(self, size: tuple[int, int]):
        r = self._renderers.get(size)
        if r is None:
            from lerobot_hep.sim._mujoco import register_exit_hook

            mj = self._mujoco
            r = mj.Renderer(self._raw.model, size[0], size[1])
            if self.fast_render:
                for flag in (mj.mjtRndFlag.mjRND_SHADOW, mj.mjtRndFlag.mjRND_REFLECTION, mj.mjtRndFlag.mjRND_SKYBOX):
                    r.scene.flags[flag] = False
            self._renderers[size] = r
            register_exit_hook()  # after mujoco.egl registered its own teardown, so ours runs first
        return r

    def _render(self, camera: str, size: tuple[int, int], depth: bool = True):
        r = self._renderer(size)
        r.update_scene(self._raw.data, camera=camera)
        rgb = r.render().copy()
        if not depth:
            return rgb, None
        r.enable_depth_rendering()
        d = r.render().astype(np.float32)
        r.disable_depth_rendering()
        return rgb, d

    def rgbd_frames(self) -> list:
        """``RGBDFrame`` per point-cloud camera (world frame; optionally with depth noise)."""
        from lerobot_hep.pointcloud import RGBDFrame, add_depth_noise, mujoco_camera_intrinsics, mujoco_camera_to_world

        frames = []
        model, data = self._raw.model, self._raw.data
        for cam in self.cameras:
            rgb, depth = self._render(cam, self.image_size)
            if self.depth_noise:
                depth = add_depth_noise(depth, self._generator).numpy()
            frames.append(RGBDFrame(rgb, depth, mujoco_camera_intrinsics(model, cam, *self.image_size),
                                    mujoco_camera_to_world(model, data, cam)))
        return frames

    def _observation(self) -> dict:
        from lerobot_hep.pointcloud import fuse_point_cloud

        frames = self.rgbd_frames()
        cloud = fuse_point_cloud(frames, C.WORKSPACE_MIN, C.WORKSPACE_MAX, self.num_points, self._generator,
                                 self.sampling).numpy()
        obs = {"point_cloud": cloud, "agent_pos": self.state_vector()}
        if self.pixel_cameras:
            rgb = {cam: f.rgb for cam, f in zip(self.cameras, frames, strict=True)}
            obs["pixels"] = {c: _upright(rgb[c] if c in rgb else self._render(c, self.image_size, depth=False)[0])
                             for c in self.pixel_cameras}
        return obs

    def _info(self) -> dict:
        return {"is_success": bool(self.success), "episode_seed": self.episode_seed}

    def make_expert(self, hold_steps: int = 5):
        """Meta-World's scripted policy for the current episode (call right after ``reset``); see
        :class:`lerobot_hep.metaworld.expert.MetaWorldExpert`."""
        from lerobot_hep.metaworld.expert import MetaWorldExpert

        return MetaWorldExpert(self, hold_steps=hold_steps)


def _upright(img: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(img[::-1, ::-1])

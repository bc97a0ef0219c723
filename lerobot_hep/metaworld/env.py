"""Gymnasium env: one Meta-World V3 task seen as a coloured point cloud, driven by absolute translation targets.

Observation (dict), the keys of :class:`lerobot_hep.envs.base.PointCloudEnv`:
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

import numpy as np
from gymnasium import spaces

from lerobot_hep.envs.base import PointCloudEnv
from lerobot_hep.metaworld import constants as C
from lerobot_hep.pointcloud import RGBDFrame, add_depth_noise, mujoco_camera_intrinsics, mujoco_camera_to_world


class HEPMetaWorldEnv(PointCloudEnv):
    """One Meta-World V3 task (``constants.TASK_NAMES``) as a gymnasium env; see the module doc.

    Args:
        task: Meta-World task name, e.g. ``"reach-v3"``.
        fast_render: shadows, reflections and skybox off (several times faster RGB on CPU; the cloud's geometry is
            unchanged: with the skybox on, only background pixels far outside the workspace read other depths).
            Every render is without anti-aliasing (``RendererCache``).
        **options: :class:`PointCloudEnv`'s (``num_points``, ``cameras`` from ``constants.ALL_CAMERAS``,
            ``pixel_cameras``, ``episode_length`` (default 500, Meta-World's ``max_path_length``), ...).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": C.RENDER_FPS}
    NAME = "hep_metaworld"
    TASK_NAMES = C.TASK_NAMES
    STATE_NAMES = ACTION_NAMES = C.STATE_NAMES
    ROBOT_TYPE = "sawyer"
    WORKSPACE_MIN, WORKSPACE_MAX = C.WORKSPACE_MIN, C.WORKSPACE_MAX
    ALL_CAMERAS, CAMERAS, PIXEL_CAMERAS = C.ALL_CAMERAS, C.CAMERAS, C.PIXEL_CAMERAS
    IMAGE_SIZE = C.DEFAULT_IMAGE_SIZE
    default_episode_length = C.MAX_EPISODE_STEPS

    @staticmethod
    def describe(task: str) -> str:
        return C.TASKS[task]

    def __init__(self, task: str = "reach-v3", fast_render: bool = True, **options):
        self.fast_render = bool(fast_render)
        self.raw_observation: np.ndarray | None = None  # Meta-World's 39-D state (its scripted policies read it)
        super().__init__(task, **options)
        self._raw.max_path_length = max(self._max_episode_steps, C.MAX_EPISODE_STEPS)  # we truncate ourselves

    def _build_world(self) -> None:
        from lerobot_hep.envs.headless_mujoco import RendererCache, mujoco  # MUJOCO_GL before metaworld's import
        # isort: split

        import metaworld
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS, ML1_args_kwargs

        task = self.task
        self._raw = ALL_V3_ENVIRONMENTS[task]()
        kwargs = dict(ML1_args_kwargs[task]["kwargs"])
        kwargs.pop("task_id", None)
        space = self._raw._random_reset_space
        # Meta-World's own task plumbing (goal visible in its state vector, which its scripted policies read); the
        # placeholder rand_vec is replaced at every reset by one drawn from the episode seed.
        kwargs.update(rand_vec=(space.low + space.high) / 2, env_cls=type(self._raw), partially_observable=False)
        self._raw.set_task(metaworld._encode_task(task, kwargs))
        self.action_scale = float(self._raw.action_scale)

        def fast(renderer) -> None:
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                         mujoco.mjtRndFlag.mjRND_SKYBOX):
                renderer.scene.flags[flag] = False

        self._renderers = RendererCache(self._raw.model, configure=fast if self.fast_render else None)

    def _reset_world(self, seed: int) -> bool:
        raw = self._raw
        raw.seed(seed)
        raw._freeze_rand_vec, raw.seeded_rand_vec = False, True  # draw placement (with its rejection loops) ...
        self.raw_observation, _ = raw.reset()
        raw._freeze_rand_vec = True  # ... once, from the seed; later internal calls reuse it
        return False

    def _apply_action(self, action) -> tuple[float, bool]:
        if self.raw_observation is None:
            raise RuntimeError("hep_metaworld: call reset() before step()")
        self.raw_observation, reward, _, _, info = self._raw.step(self.absolute_to_delta(action))
        return float(reward), bool(info["success"])

    def close(self):
        renderers = getattr(self, "_renderers", None)  # absent when __init__ raised before making it
        if renderers is not None:
            renderers.close()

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

    def rgbd_frames(self) -> list[RGBDFrame]:
        frames = []
        model, data = self._raw.model, self._raw.data
        for cam in self.cameras:
            rgb, depth = self._renderers.rgbd(data, cam, self.image_size)
            if self.depth_noise:
                depth = add_depth_noise(depth, self._generator).numpy()
            frames.append(RGBDFrame(rgb, depth, mujoco_camera_intrinsics(model, cam, *self.image_size),
                                    mujoco_camera_to_world(model, data, cam)))
        return frames

    def _render_rgb(self, camera: str, size: tuple[int, int]) -> np.ndarray:
        return self._renderers.rgb(self._raw.data, camera, size)

    def _display(self, rgb: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(rgb[::-1, ::-1])  # Meta-World's cameras render upside down

    def _state_space(self) -> spaces.Box:
        return spaces.Box(np.array([*C.HAND_MIN, 0], dtype=np.float32), np.array([*C.HAND_MAX, 1], dtype=np.float32),
                          dtype=np.float32)

    def _action_space(self) -> spaces.Box:
        return spaces.Box(np.array([*self._raw.mocap_low, 0.0], dtype=np.float32),
                          np.array([*self._raw.mocap_high, 1.0], dtype=np.float32), dtype=np.float32)

    def make_expert(self, hold_steps: int = 5):
        """Meta-World's scripted policy for the current episode (call right after ``reset``); see
        :class:`lerobot_hep.metaworld.expert.MetaWorldExpert`."""
        from lerobot_hep.metaworld.expert import MetaWorldExpert

        return MetaWorldExpert(self, hold_steps=hold_steps)

"""The ``ur5e`` LeRobot robot: pose10 end-effector state and actions, RGB + depth per camera, safety layer.

Observation (``observation_features``): the 10 pose10 scalars ``x.pos .. gripper.pos`` (measured TCP pose +
measured gripper closing; LeRobot stacks them into ``observation.state`` (10,)), per camera ``<name>``
(H, W, 3) uint8 RGB and ``<name>_depth`` (H, W, 1) uint16 depth in millimetres aligned to colour (0 = invalid;
LeRobot stores it as a depth video and decodes it to float). With ``point_cloud_points > 0`` the dict also carries
``point_cloud`` (N, 6) float32 fused from all cameras with the calibration (not a recorded feature: see
``lerobot_hep.real.rollout``). Action: the same 10 keys, an absolute TCP target + gripper command, streamed one
servo target per call (10 Hz).
"""

from __future__ import annotations

import logging
from functools import cached_property

import numpy as np
from lerobot.robots.robot import Robot
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from lerobot_hep.policy.geometry import from_pose10, to_pose10

from . import link
from .backends import make_backends
from .config_ur5e import UR5eConfig
from .errors import InvalidCommandError, SafetyFault
from .pose import POSE10_KEYS, dict_to_pose10, pose10_to_dict
from .safety import SafetyLimits, SafetyMonitor, check_tcp_in_workspace, clamp_command

logger = logging.getLogger(__name__)


class UR5e(Robot):
    config_class = UR5eConfig
    name = "ur5e"

    def __init__(self, config: UR5eConfig):
        super().__init__(config)
        self.config = config
        self.backends = make_backends(config)
        self.arm, self.gripper, self.cameras = self.backends.arm, self.backends.gripper, self.backends.cameras
        self.limits = SafetyLimits(config.workspace_min, config.workspace_max, config.max_linear_speed,
                                   config.max_angular_speed, config.control_period_s, config.max_frame_age_s)
        self.safety = SafetyMonitor(self.limits, self.arm)
        self.calibration_data = None
        self._connected = False
        self._last_target: np.ndarray | None = None
        self.last_clamp = None
        self._steps = 0

    @property
    def world(self):
        """The shared SimWorld (backend="sim"), else None."""
        return self.backends.world

    # ----------------------------------------------------------------------------------------- features
    @cached_property
    def _camera_shapes(self) -> dict[str, tuple[int, int]]:
        return {n: (c.height, c.width) for n, c in self.cameras.items()}

    @property
    def observation_features(self) -> dict:
        feats: dict = {k: float for k in POSE10_KEYS}
        for n, (h, w) in self._camera_shapes.items():
            feats[n] = (h, w, 3)
            feats[f"{n}_depth"] = (h, w, 1)
        return feats

    @property
    def action_features(self) -> dict:
        return {k: float for k in POSE10_KEYS}

    # ----------------------------------------------------------------------------------------- lifecycle
    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def is_calibrated(self) -> bool:
        return True  # nothing motor-level to calibrate; camera extrinsics: python -m lerobot_hep.real.calibrate

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    def connect(self, calibrate: bool = True) -> None:
        """Connect cameras, arm and gripper. Refuses (OutsideWorkspaceError, naming axis and distance) while the
        measured TCP is outside the workspace box, before the gripper is activated; the measured pose becomes the
        last target, so the first command ramps from where the arm is (``send_action``), never from a stale one."""
        if self._connected:
            raise DeviceAlreadyConnectedError(f"{self} already connected")
        self._connected = True  # so disconnect() releases whatever got connected if a step below fails
        try:
            if self.config.calibration_path:
                from .calibration import load_calibration

                self.calibration_data = load_calibration(self.config.calibration_path)
            for cam in self.cameras.values():
                cam.connect()
            self.arm.connect()
            self.safety.reset()
            self.safety.check_arm()
            pos, rot = self.arm.tcp_pose()
            check_tcp_in_workspace(pos, self.limits)
            self.gripper.connect()  # after the check: activating a Robotiq opens and closes it
            self._last_target = to_pose10(pos, rot, self.gripper.position())
            self._steps = 0
            link.register(self)
        except BaseException:
            self.disconnect()
            raise
        logger.info("%s connected (backend=%s, %d cameras)", self, self.config.backend, len(self.cameras))

    def disconnect(self) -> None:
        """Stop the arm and release every device; never raises (errors are logged), idempotent."""
        link.unregister(self)
        self.safety.halt()
        for what, fn in [("arm", self.arm.disconnect), ("gripper", self.gripper.disconnect),
                         *[(f"camera {n}", c.disconnect) for n, c in self.cameras.items()]]:
            try:
                fn()
            except Exception as e:  # noqa: BLE001  release the rest anyway
                logger.error("disconnecting %s failed: %s", what, e)
        self._connected = False

    def last_target(self) -> np.ndarray | None:
        """Last pose10 target actually sent (after the safety clamp)."""
        return None if self._last_target is None else self._last_target.copy()

    # ----------------------------------------------------------------------------------------- I/O
    def _require_connected(self):
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected")

    def _apply_scripted_camera_fault(self):
        cfg = self.config
        if cfg.backend == "sim" and cfg.sim_fault == "stale_camera" and 0 <= cfg.sim_fault_after <= self._steps:
            for cam in self.cameras.values():
                cam.freeze()

    def get_observation(self) -> dict:
        self._require_connected()
        self.safety.check_arm()
        try:
            pos, rot = self.arm.tcp_pose()
            g = self.gripper.position()
        except SafetyFault as e:
            self.safety.trip(e)
        obs = dict(zip(POSE10_KEYS, to_pose10(pos, rot, g).astype(np.float32).tolist(), strict=True))
        self._apply_scripted_camera_fault()
        frames = {n: c.read() for n, c in self.cameras.items()}
        self.safety.check_frames(frames)
        for n, f in frames.items():
            obs[n] = f.rgb
            depth = np.nan_to_num(f.depth, nan=0.0, posinf=0.0)
            depth[(depth > self.config.max_depth_m) | (depth < 0)] = 0.0
            obs[f"{n}_depth"] = np.round(depth * 1000.0).astype(np.uint16)[..., None]
        if self.config.point_cloud_points > 0:
            obs["point_cloud"] = self.point_cloud(frames)
        return obs

    def camera_extrinsics(self, name: str) -> np.ndarray:
        """(4, 4) cam -> base of camera ``name``: from the calibration file, else (sim only) ground truth."""
        cam = self.cameras[name]
        if self.calibration_data is not None:
            return self.calibration_data.by_serial(cam.serial).cam_to_base
        if hasattr(cam, "cam_to_base"):
            return cam.cam_to_base()
        raise RuntimeError(f"no extrinsics for camera {name!r}: set robot.calibration_path")

    def point_cloud(self, frames, num_points: int | None = None) -> np.ndarray:
        """Fused (N, 6) cloud from ``frames`` {name: CameraFrame} via lerobot_hep.pointcloud (the sim's code path);
        N = ``num_points`` or ``config.point_cloud_points`` (1024 when both are unset)."""
        from lerobot_hep.pointcloud import RGBDFrame, fuse_point_cloud

        rgbd = [RGBDFrame(f.rgb, np.where(f.depth > self.config.max_depth_m, 0.0, f.depth),
                          self.cameras[n].intrinsics, self.camera_extrinsics(n)) for n, f in frames.items()]
        return fuse_point_cloud(rgbd, self.config.point_cloud_min, self.config.point_cloud_max,
                                num_points or self.config.point_cloud_points or 1024, method="fps").numpy()

    def send_action(self, action: dict) -> dict:
        """Clamp ``action`` (pose10 dict) through the safety layer and stream it; returns what was sent.

        The clamp is relative to the TCP pose measured now (also for the first command after connect), so a far
        target is approached in steps of at most ``max_linear_speed / fps`` m and ``max_angular_speed / fps`` rad.

        Raises a SafetyFault subclass (after stopping the arm) on a latched fault, connection loss, protective or
        emergency stop, or an invalid action.
        """
        self._require_connected()
        self.safety.check_arm()
        try:
            target = dict_to_pose10(action)
        except KeyError as e:
            self.safety.trip(InvalidCommandError(str(e)))
        try:
            pos, rot, g = from_pose10(target)
            ref_pos, ref_rot = self.arm.tcp_pose()
            res = clamp_command(pos, rot, g, ref_pos, ref_rot, self.limits)
            self.arm.servo_pose(res.pos, res.rot)
            self.gripper.move(res.gripper)
        except SafetyFault as e:
            self.safety.trip(e)
        except BaseException:
            self.safety.halt()  # anything unexpected (also Ctrl-C) while commanding: stop first
            raise
        if res.clamped_workspace or res.clamped_linear or res.clamped_angular:
            logger.debug("action clamped (workspace=%s linear=%s angular=%s)", res.clamped_workspace,
                         res.clamped_linear, res.clamped_angular)
        self.last_clamp = res
        self._last_target = to_pose10(res.pos, res.rot, res.gripper)
        self._steps += 1
        return pose10_to_dict(self._last_target)

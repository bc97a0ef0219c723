"""Constants of the MuJoCo UR5e tabletop suite (robot-base frame, metres, z up). No mujoco import.

The robot base is at the origin, the table top at ``z = 0``. ``WORKSPACE_MIN/MAX`` is the box the policy sees
(point clouds are cropped to it, the voxel grid spans it); objects spawn inside ``SPAWN_MIN/MAX`` (xy only).
"""

from __future__ import annotations

import math

from lerobot_hep.pointcloud import DEFAULT_IMAGE_SIZE as DEFAULT_IMAGE_SIZE  # re-exported: (H, W) of the cameras
from lerobot_hep.pointcloud import UR5E_WORKSPACE_MAX, UR5E_WORKSPACE_MIN

CONTROL_HZ = 10  # the paper's real recording rate
CONTROL_DT = 1.0 / CONTROL_HZ
PHYSICS_DT = 0.002
SUBSTEPS = round(CONTROL_DT / PHYSICS_DT)

WORKSPACE_MIN, WORKSPACE_MAX = UR5E_WORKSPACE_MIN, UR5E_WORKSPACE_MAX
SPAWN_MIN = (0.38, -0.12)
SPAWN_MAX = (0.62, 0.12)

# End-effector (TCP) targets are clamped into this box so no action can drive the fingers into the table or out of
# reach; it is a little larger than the workspace so the policy is never clamped inside its own box.
SAFE_MIN = (0.22, -0.32, 0.02)  # z: the finger pads reach 18 mm below the TCP
SAFE_MAX = (0.78, 0.32, 0.45)

# Universal Robots' published UR5e DH parameters (standard DH: Rz(theta) Tz(d) Tx(a) Rx(alpha)).
UR5E_DH_D = (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
UR5E_DH_A = (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
UR5E_DH_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
ARM_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
# A "tool down" configuration in front of the robot; reset() solves IK from here for HOME_EE_POS.
HOME_JOINTS = (math.pi, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)
HOME_EE_POS = (0.45, 0.0, 0.30)
TCP_OFFSET = 0.145  # flange -> TCP (centre of the finger pads), like a Robotiq 2F-85 on its coupling

GRIPPER_STROKE = 0.085  # 2F-85: 0-85 mm between the pads
FINGER_TRAVEL = GRIPPER_STROKE / 2
GRIPPER_SLEW_PER_STEP = 0.34  # command units per control step: a full stroke takes ~0.3 s
MAX_JOINT_STEP = 0.3  # rad per control step (3 rad/s, just under the UR5e's joint speed limit)

CAMERAS = ("front", "left", "right")  # every camera of the scene, all fused into the cloud by default
PIXEL_CAMERAS = ("front",)  # returned as images by default (the diffusion baseline's view)

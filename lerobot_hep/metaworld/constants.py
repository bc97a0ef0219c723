"""Constants of the Meta-World wrapper (Meta-World's world frame, metres, z up; the table top is at z = 0).
Pure Python: no metaworld / mujoco import.

``WORKSPACE_MIN/MAX`` is the box the policy sees: point clouds are cropped to it and HEP's voxel grid spans it
(``lerobot_hep/configs/hep_metaworld_cpu.json`` uses the same numbers). It is square in x and y (HEP requires it)
and covers the hand, the objects and the goals of every task in ``TASK_NAMES`` (measured over the scripted experts'
rollouts: x within +-0.35, y 0.38..1.0, hand z up to 0.43).
"""

from __future__ import annotations

# Tasks whose Meta-World scripted policy was checked to succeed through this wrapper (docs/metaworld.md has the
# measured rates). Any other V3 task name is refused with a ValueError.
TASKS = {
    "reach-v3": "reach the red goal",
    "button-press-topdown-v3": "press the button down",
    "drawer-open-v3": "open the drawer",
    "push-v3": "push the puck to the goal",
    "door-open-v3": "open the door",
}
TASK_NAMES = tuple(TASKS)

WORKSPACE_MIN = (-0.35, 0.35, -0.02)
WORKSPACE_MAX = (0.35, 1.05, 0.5)

# Bounds of Meta-World's hand position (SawyerXYZEnv._HAND_SPACE), for the observation space.
HAND_MIN = (-0.525, 0.348, -0.0525)
HAND_MAX = (0.525, 1.025, 0.7)

CAMERAS = ("corner", "corner3", "topview")  # fused into the point cloud by default
PIXEL_CAMERAS = ("corner2",)  # returned as images by default (LeRobot's own Meta-World env uses corner2)
ALL_CAMERAS = ("topview", "corner", "corner2", "corner3", "behindGripper", "gripperPOV")
DEFAULT_IMAGE_SIZE = (120, 160)

STATE_NAMES = ("x", "y", "z", "gripper")  # HEP's xyz_gripper layout, for observation.state and action
MAX_EPISODE_STEPS = 500  # Meta-World's max_path_length
RENDER_FPS = 80  # Meta-World: frame_skip 5 x timestep 2.5 ms

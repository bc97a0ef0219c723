"""A tiny generated LeRobot dataset where the keypose is learnable: reach a coloured block, grasp it, lift it.

Each episode places a red block at a random position and yaw on a grey table patch inside the workspace; the
scripted trajectory moves the gripper above the block (pause = keyframe), down to it (pause), closes the gripper
(keyframe) and lifts (last frame = keyframe). The point cloud holds table and block surface points.
Only numpy/torch + LeRobotDataset: the policy tests do not depend on the MuJoCo suite.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_hep.policy.geometry import POSE10

WORKSPACE_MIN = (0.3, -0.2, -0.02)
WORKSPACE_MAX = (0.7, 0.2, 0.38)
DOWN = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # gripper pointing down


def rot6d(rot: np.ndarray) -> np.ndarray:
    """Matrix -> [R00, R10, R01, R11, R02, R12] (geometry.POSE10)."""
    return rot[:2, :].T.reshape(6)


def yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def block_cloud(center: np.ndarray, yaw: float, num_points: int, rng: np.random.Generator) -> np.ndarray:
    """``(num_points, 6)`` cloud: 3/4 table points around the block, 1/4 on the block's top and sides.

    The table patch is symmetric about the workspace axis and 1.6 voxels (16^3 grid) inside its x/y faces, so the
    equivariance tests can rotate scenes by 90 degrees and shift them by a voxel without losing points.
    """
    n_block = num_points // 4
    table = np.column_stack(
        [rng.uniform(0.34, 0.66, num_points - n_block), rng.uniform(-0.16, 0.16, num_points - n_block),
         np.zeros(num_points - n_block)]
    )
    local = rng.uniform(-0.02, 0.02, (n_block, 3))
    face = rng.integers(0, 3, n_block)
    local[np.arange(n_block), face] = np.sign(rng.uniform(-1, 1, n_block)) * 0.02
    local[face == 2, 2] = 0.02  # top face instead of bottom
    block = local @ yaw_matrix(yaw).T + center
    xyz = np.concatenate([table, block])
    rgb = np.concatenate([np.full((len(table), 3), 0.5), np.tile([0.9, 0.1, 0.1], (n_block, 1))])
    return np.concatenate([xyz, rgb], axis=1).astype(np.float32)


def episode(seed: int, num_points: int = 256):
    """Returns ``(clouds (T, N, 6), states (T, 10), actions (T, 10))`` of one pick-and-lift episode."""
    rng = np.random.default_rng(seed)
    center = np.array([rng.uniform(0.42, 0.58), rng.uniform(-0.08, 0.08), 0.02])
    yaw = rng.uniform(-np.pi, np.pi)
    grasp_rot = yaw_matrix(yaw) @ DOWN
    home = np.array([0.5, 0.0, 0.3])
    waypoints = [  # (position, gripper, moving steps, pause steps)
        (center + [0, 0, 0.12], 0.0, 8, 3),
        (center + [0, 0, 0.0], 0.0, 5, 3),
        (center + [0, 0, 0.0], 1.0, 1, 3),
        (center + [0, 0, 0.15], 1.0, 6, 1),
    ]
    targets, grippers = [], []
    pos = home
    for goal, grip, move, pause in waypoints:
        for a in np.linspace(0, 1, move + 1)[1:]:
            targets.append(pos + a * (goal - pos))
            grippers.append(grip)
        targets += [goal] * pause
        grippers += [grip] * pause
        pos = goal
    actions = np.array([np.concatenate([p, rot6d(grasp_rot), [g]]) for p, g in zip(targets, grippers, strict=True)])
    states = np.concatenate([[np.concatenate([home, rot6d(grasp_rot), [0.0]])], actions[:-1]])
    cloud = block_cloud(center, yaw, num_points, rng)
    clouds = np.repeat(cloud[None], len(actions), axis=0)
    return clouds, states.astype(np.float32), actions.astype(np.float32)


def make_dataset(root: Path, episodes: int = 6, num_points: int = 256, seed: int = 0):
    """Write a LeRobotDataset v3 with ``observation.point_cloud``, ``observation.state`` and ``action``."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    names = ["x", "y", "z", "r00", "r10", "r01", "r11", "r02", "r12", "gripper"]
    assert len(names) == POSE10.dim
    features = {
        "observation.point_cloud": {"dtype": "float32", "shape": (num_points, 6), "names": None},
        "observation.state": {"dtype": "float32", "shape": (10,), "names": names},
        "action": {"dtype": "float32", "shape": (10,), "names": names},
    }
    ds = LeRobotDataset.create("local/hep_synthetic", fps=10, features=features, root=root, use_videos=False)
    for e in range(episodes):
        clouds, states, actions = episode(seed + e, num_points)
        for cloud, state, action in zip(clouds, states, actions, strict=True):
            ds.add_frame({"observation.point_cloud": cloud, "observation.state": state, "action": action,
                          "task": "pick up the red block"})
        ds.save_episode()
    ds.finalize()
    return ds

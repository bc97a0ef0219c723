"""Scene: headless rendering, camera calibration, point-cloud geometry, IK control and clamping."""

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco")

from lerobot_hep.pointcloud import crop_to_workspace, depth_to_points, project_points  # noqa: E402
from lerobot_hep.sim import constants as C  # noqa: E402
from lerobot_hep.sim.scene import UR5eScene  # noqa: E402
from lerobot_hep.sim.tasks import make_task  # noqa: E402
from lerobot_hep.sim.tasks.base import BLOCK_HALF, free_body_pose  # noqa: E402
from lerobot_hep.sim.transforms import rotation_error, tool_down  # noqa: E402


@pytest.fixture(scope="module")
def reach_scene(small_image):
    scene = UR5eScene(make_task("reach_target"), small_image)
    yield scene
    scene.close()


def test_headless_rgbd(reach_scene, small_image):
    rgb, depth = reach_scene.render_rgbd("front")
    assert rgb.shape == (*small_image, 3) and rgb.dtype == np.uint8 and depth.dtype == np.float32
    assert rgb.std() > 10  # not a blank frame
    # The centre ray of the front camera hits the table/objects roughly 1 m away.
    assert 0.5 < depth[small_image[0] // 2, small_image[1] // 2] < 1.5


def test_one_pass_rgbd_is_mujoco_renderers_two_passes(reach_scene):
    """RendererCache.rgbd reads colour and depth from one render; mujoco.Renderer renders each on its own (depth with
    segmentation flags). Same pixels, bit for bit, on every camera of a scene with objects in view."""
    reach_scene.reset(3)
    renderer = reach_scene._renderers.get(reach_scene.image_size)
    for cam in reach_scene.cameras:
        rgb, depth = reach_scene.render_rgbd(cam)
        renderer.update_scene(reach_scene.data, camera=cam)
        expect_rgb = renderer.render().copy()
        renderer.enable_depth_rendering()
        expect_depth = renderer.render().copy()
        renderer.disable_depth_rendering()
        assert np.array_equal(rgb, expect_rgb), cam
        assert np.array_equal(depth, expect_depth), cam
        assert np.isfinite(depth).all() and 0.2 < float(np.median(depth)) < 3.0


def test_camera_to_base_projects_known_sphere(reach_scene):
    """The target sphere's centre, projected with K and the extrinsics, lands on red pixels at the right depth."""
    task = reach_scene.task
    reach_scene.reset(3)
    for cam in reach_scene.cameras:
        rgb, depth = reach_scene.render_rgbd(cam)
        k, pose = reach_scene.camera_intrinsics(cam), reach_scene.camera_to_base(cam)
        assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-9)
        u, v, z = project_points(task.target[None], k, pose)[0].tolist()
        ui, vi = round(u), round(v)
        r, g, b = rgb[vi, ui].astype(int)
        assert r > 120 and r > 2 * g and r > 2 * b, (cam, rgb[vi, ui])
        # Depth at the centre pixel: the sphere's front surface, about one radius (2 cm) nearer than its centre.
        assert abs((z - depth[vi, ui]) - 0.02) < 0.004, (cam, z, depth[vi, ui])


def test_block_points_lie_on_its_faces():
    scene = UR5eScene(make_task("pick_lift"), (240, 320))
    try:
        scene.reset(5)
        pos, rot = free_body_pose(scene, "block_joint")
        pts = []
        for cam in scene.cameras:
            rgb, depth = scene.render_rgbd(cam)
            pts.append(depth_to_points(depth, scene.camera_intrinsics(cam), scene.camera_to_base(cam), rgb))
        cloud = crop_to_workspace(torch.cat(pts), C.WORKSPACE_MIN, C.WORKSPACE_MAX).numpy()
        local = (cloud[:, :3] - pos) @ rot  # block frame
        near = np.all(np.abs(local) < BLOCK_HALF + 0.01, axis=1) & (cloud[:, 2] > 0.002)
        on_block = local[near]
        assert len(on_block) > 200
        # Each point is on the surface of the cube: its largest |coordinate| equals the half size.
        err = np.abs(np.abs(on_block).max(axis=1) - BLOCK_HALF)
        assert np.percentile(err, 99) < 0.003, np.percentile(err, 99)
        assert np.all(np.abs(on_block) < BLOCK_HALF + 0.003)
        # The block is red: those points carry its colour.
        assert np.median(cloud[near, 3]) > 0.5 and np.median(cloud[near, 4]) < 0.35
    finally:
        scene.close()


def test_ik_tracks_targets_and_clamps(reach_scene):
    reach_scene.reset(0)
    target, rot = np.array([0.6, -0.1, 0.08]), tool_down(0.6)
    for _ in range(20):
        reach_scene.set_ee_target(target, rot, 0.0)
        reach_scene.step_control()
    pos, cur = reach_scene.ee_pose()
    assert np.linalg.norm(pos - target) < 0.002 and np.linalg.norm(rotation_error(cur, rot)) < 0.01  # geodesic angle
    # Unreachable / out-of-box / malformed targets: the TCP stays in the safe box and nothing blows up.
    for tgt, r in [((2.0, 2.0, 2.0), np.eye(3)), ((0.5, 0.0, -1.0), 3 * np.random.default_rng(0).normal(size=(3, 3))),
                   ((np.nan, 0, 0), np.eye(3))]:
        for _ in range(15):
            reach_scene.set_ee_target(np.array(tgt), r, 2.0)
            reach_scene.step_control()
        pos, _ = reach_scene.ee_pose()
        assert np.isfinite(reach_scene.data.qpos).all()
        assert np.all(pos >= np.array(C.SAFE_MIN) - 0.01) and np.all(pos <= np.array(C.SAFE_MAX) + 0.01)
        q = reach_scene.joint_positions()
        assert np.all(q >= reach_scene.ik.lower - 1e-6) and np.all(q <= reach_scene.ik.upper + 1e-6)
    assert 0.95 < reach_scene.gripper_position() <= 1.0  # command 2.0 clipped to fully closed

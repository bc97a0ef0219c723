"""Pure helpers of lerobot_hep.viz.rerun_log (exact numbers) and a tiny recording read back from its .rrd file."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from lerobot_hep.viz import rerun_log as rl

from .rrd import rrd_column, rrd_entity_rows

WMIN, WMAX, G = (0.3, -0.2, -0.02), (0.7, 0.2, 0.38), 8


def peaked_heatmap(seed=0):
    """A normalized (G, G, G) grid with distinct values and a clear peak at voxel (5, 2, 1)."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 1, (G, G, G)) ** 6
    p[5, 2, 1] = 50.0
    return p / p.sum()


def test_import_does_not_load_rerun_or_matplotlib():
    code = ("import sys, lerobot_hep, lerobot_hep.viz, lerobot_hep.viz.rerun_log, lerobot_hep.viz.plots, "
            "lerobot_hep.viz.visualize, lerobot_hep.viz.eval_recorder; "
            "print(sorted(m for m in ('rerun', 'matplotlib', 'mujoco') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_heatmap_threshold_is_exact_and_sorted():
    p = peaked_heatmap()
    thr = float(np.quantile(p, 0.9))
    vox = rl.heatmap_voxels(p, WMIN, WMAX, threshold=thr)
    expected = {tuple(i) for i in np.argwhere(p > thr)}
    assert {tuple(i) for i in vox.index} == expected and len(vox.index) == len(expected)
    assert np.array_equal(vox.probs, p[tuple(vox.index.T)].astype(np.float32))
    assert np.all(np.diff(vox.probs) <= 0)
    assert tuple(vox.argmax_index) == (5, 2, 1) and vox.max_prob == pytest.approx(p.max())
    # centres follow the policy's voxel convention exactly
    from lerobot_hep.policy.voxelize import voxel_center

    ref = voxel_center(torch.as_tensor(vox.index), WMIN, WMAX, G, dtype=torch.float64).numpy()
    np.testing.assert_allclose(vox.centres, ref, atol=1e-7)
    np.testing.assert_allclose(vox.argmax_centre, ref[0], atol=1e-7)
    np.testing.assert_allclose(vox.half_size, 0.4 * 0.05, rtol=1e-6)  # 0.8 x half of a 0.05 m voxel


def test_heatmap_relative_threshold_cap_and_batch_dim():
    p = peaked_heatmap(1)
    vox = rl.heatmap_voxels(p[None], WMIN, WMAX, relative_threshold=0.001)
    assert len(vox.index) == int((p >= 0.001 * p.max()).sum())
    capped = rl.heatmap_voxels(p, WMIN, WMAX, relative_threshold=0.0, max_voxels=7)
    top7 = np.sort(p.reshape(-1))[::-1][:7]
    np.testing.assert_allclose(capped.probs, top7.astype(np.float32))
    # colours: the argmax is the brightest, opaque voxel
    assert tuple(capped.colours[0]) == (255, 255, 230, 255)
    with pytest.raises(ValueError, match="heatmap"):
        rl.heatmap_voxels(np.ones((4, 4, 5)), WMIN, WMAX)


def test_heat_colours_endpoints_and_monotone_alpha():
    c = rl.heat_colours(np.array([0.0, 0.35, 0.75, 1.0, 2.0]))
    assert c.dtype == np.uint8 and c.shape == (5, 4)
    assert c[:4, :3].tolist() == [[90, 0, 40], [230, 30, 20], [255, 210, 0], [255, 255, 230]]
    assert c[0, 3] == 90 and c[3, 3] == 255 and tuple(c[4]) == tuple(c[3])  # clipped above 1
    assert np.all(np.diff(c[:4, 3].astype(int)) > 0)


def test_pose_frame_recovers_rotation():
    yaw = 0.7
    rot = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]) @ np.diag([1, -1, -1])
    pose = np.concatenate([[0.5, 0.1, 0.2], rot[:2, :].T.reshape(6), [0.8]])
    pos, r, grip = rl.pose_frame(torch.as_tensor(pose, dtype=torch.float32))
    np.testing.assert_allclose(pos, [0.5, 0.1, 0.2], atol=1e-7)
    np.testing.assert_allclose(r, rot, atol=1e-6)
    assert grip == pytest.approx(0.8)
    pos, r, grip = rl.pose_frame([0.4, 0.0, 0.1, 1.0])
    assert np.array_equal(r, np.eye(3)) and grip == 1.0


def test_the_yaw_arrow_is_the_end_effector_x_axis_of_a_pose_at_that_yaw():
    from lerobot_hep.policy.geometry import pose10_yaw

    for yaw in (0.7, 2.5, -1.9):  # a gripper pointing down, turned to yaw: its x axis is horizontal
        turn = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        rot = turn @ np.diag([1, -1, -1])
        pose = np.concatenate([[0.5, 0.1, 0.2], rot[:2, :].T.reshape(6), [0.8]])
        _, r, _ = rl.pose_frame(pose)
        np.testing.assert_allclose(rl.yaw_arrow(pose10_yaw(pose), 0.1), 0.1 * r[:, 0], atol=1e-6)


def test_cloud_and_image_conversion():
    cloud = np.array([[0.1, 0.2, 0.3, 0.0, 0.5, 1.0], [np.nan, 0, 0, 1, 1, 1], [0.4, 0.5, 0.6, 1.2, -0.1, 0.25]])
    xyz, rgb = rl.cloud_arrays(torch.as_tensor(cloud))
    assert xyz.shape == (2, 3) and rgb.dtype == np.uint8
    assert rgb.tolist() == [[0, 128, 255], [255, 0, 64]]
    chw = torch.linspace(0, 1, 3 * 4 * 5).reshape(3, 4, 5)
    hwc = rl.to_hwc_uint8(chw)
    assert hwc.shape == (4, 5, 3) and hwc[0, 0, 0] == 0 and hwc[-1, -1, -1] == 255
    assert np.array_equal(rl.to_hwc_uint8(hwc), hwc)


def test_episode_keyframes_match_policy_discovery():
    from lerobot_hep.policy.keyframes import discover_keyframes
    from tests.policy.synthetic_data import episode

    _, states, actions = episode(3)
    idx, keyposes = rl.episode_keyframes(states, actions)
    assert idx == discover_keyframes(states[:, :3], actions[:, -1])
    assert idx[-1] == len(states) - 1 and len(idx) >= 3
    np.testing.assert_array_equal(keyposes, actions[idx, :3])


def test_tiny_episode_recording_reads_back(tmp_path):
    from tests.policy.synthetic_data import episode

    clouds, states, actions = episode(0, num_points=64)
    path = tmp_path / "tiny.rrd"
    rec = rl.open_recording("test", save=path)
    rl.log_setup(rec, WMIN, WMAX, cameras=["front"])
    heat = peaked_heatmap()
    for t in range(5):
        rl.set_frame(rec, t)
        rl.log_observation(rec, cloud=clouds[t], state=states[t], action=actions[t],
                           images={"front": np.full((6, 8, 3), 40 * t, np.uint8)}, path=states[: t + 1, :3])
    rl.set_frame(rec, 0)
    vox = rl.log_heatmap(rec, heat, WMIN, WMAX, threshold=1e-3, keypose=[0.5, 0.0, 0.1], keypose_yaw=2.0,
                         yaw_arrow_length=0.05)
    with pytest.raises(ValueError, match="needs keypose"):
        rl.log_heatmap(rec, heat, WMIN, WMAX, keypose_yaw=2.0)
    chunk = rl.log_action_chunk(rec, actions[:6])
    idx, kp = rl.episode_keyframes(states, actions)
    rl.log_keyframes(rec, idx, kp)
    rl.close_recording(rec)

    assert path.stat().st_size > 10_000
    cli = Path(sys.executable).with_name("rerun")  # the viewer's own loader checks every chunk and the blueprint
    if cli.exists():
        proc = subprocess.run([str(cli), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0 and "verified without error" in proc.stdout + proc.stderr, proc.stderr
    rows = rrd_entity_rows(path)
    assert rows["/world/point_cloud"] == 5 and rows["/cameras/front"] == 5 and rows["/world/ee"] == 5
    assert rows["/world/policy/heatmap"] == 1 and rows["/world/keyframes"] == 1 and rows["/world/workspace"] == 1
    (centres,) = rrd_column(path, "/world/policy/heatmap", "Boxes3D:centers")
    np.testing.assert_allclose(np.array(centres), vox.centres, atol=1e-7)
    assert len(centres) == int((heat > 1e-3).sum())
    (origins,) = rrd_column(path, "/world/policy/keypose_yaw", "Arrows3D:origins")
    (vectors,) = rrd_column(path, "/world/policy/keypose_yaw", "Arrows3D:vectors")
    np.testing.assert_allclose(np.array(origins), [[0.5, 0.0, 0.1]], atol=1e-7)
    np.testing.assert_allclose(np.array(vectors), [[0.05 * np.cos(2.0), 0.05 * np.sin(2.0), 0.0]], atol=1e-7)
    (strip,) = rrd_column(path, "/world/policy/action_chunk", "LineStrips3D:strips")
    np.testing.assert_allclose(np.array(strip[0]), chunk, atol=1e-7)
    clouds_back = rrd_column(path, "/world/point_cloud", "Points3D:positions")
    np.testing.assert_allclose(np.array(clouds_back[4]), clouds[4, :, :3], atol=1e-7)
    (labels,) = rrd_column(path, "/world/keyframes", "Points3D:labels")
    assert labels == [f"kf{i} @{k}" for i, k in enumerate(idx)]
    paths = rrd_column(path, "/world/trajectory/state", "LineStrips3D:strips")
    assert [len(p[0]) for p in paths] == [1, 2, 3, 4, 5]


def test_open_recording_needs_a_sink():
    with pytest.raises(ValueError, match="save"):
        rl.open_recording("x")

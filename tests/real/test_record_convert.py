"""lerobot-record (through lerobot_hep.real.record) with the sim ur5e + sim SpaceMouse, short episodes, fault runs,
and the point-cloud conversion."""

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

SMALL_IMAGES = {"sim_image_height": 48, "sim_image_width": 64}
SMALL_IMAGE_FLAGS = [f"--robot.{k}={v}" for k, v in SMALL_IMAGES.items()]  # the same, as lerobot-record flags
LAUNCH = [sys.executable, "-m", "lerobot_hep.real.record"]  # lerobot-record as docs/hardware.md runs it
# what the recorder gets of the environment; its thread count follows the suite's (scripts/test.sh)
SUBPROCESS_ENV = {"OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"), "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl",
                  "PATH": "/usr/bin:/bin"}


def record(root, *extra, episodes=2, episode_time_s=1.2, timeout=180):
    args = ["--robot.type=ur5e", "--robot.backend=sim", f"--robot.calibration_dir={root.parent / 'cal'}",
            *SMALL_IMAGE_FLAGS,
            "--teleop.type=spacemouse", "--teleop.backend=sim", f"--teleop.calibration_dir={root.parent / 'cal'}",
            "--dataset.repo_id=local/ur5e_sim", f"--dataset.root={root}", "--dataset.fps=10",
            f"--dataset.num_episodes={episodes}", f"--dataset.episode_time_s={episode_time_s}",
            "--dataset.reset_time_s=0",
            "--dataset.single_task=sweep the workspace", "--dataset.push_to_hub=false", "--play_sounds=false",
            *extra]
    return subprocess.run(LAUNCH + args, capture_output=True, text=True, timeout=timeout, env=SUBPROCESS_ENV)


def load(root):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("local/ur5e_sim", root=root, depth_output_unit="m")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("rec") / "ds"
    proc = record(root)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return root


def test_record_writes_state_action_rgb_depth(recorded):
    ds = load(recorded)
    assert ds.meta.total_episodes == 2 and ds.meta.total_frames >= 16
    names = ds.meta.features["action"]["names"]
    assert names == ds.meta.features["observation.state"]["names"] and names[0] == "x.pos"
    assert ds.meta.features["observation.images.front_depth"]["info"]["depth_unit"] == "mm"
    from lerobot_hep.real.record import DEPTH_ENCODER  # the wrapper's depth settings reached the recording

    depth_info = ds.meta.features["observation.images.front_depth"]["info"]
    assert {name: depth_info[f"video.{name}"] for name in DEPTH_ENCODER} == DEPTH_ENCODER
    state = np.stack([ds[i]["observation.state"].numpy() for i in range(len(ds))])
    action = np.stack([ds[i]["action"].numpy() for i in range(len(ds))])
    assert np.isfinite(state).all() and np.isfinite(action).all()
    lo, hi = np.array([0.22, -0.32, 0.02]), np.array([0.78, 0.32, 0.45])
    assert (state[:, :3] >= lo - 0.01).all() and (state[:, :3] <= hi + 0.01).all()
    step = np.linalg.norm(np.diff(state[:, :3], axis=0), axis=1)
    assert step.max() <= 0.25 * 0.1 + 0.01 and step.max() > 0.002  # it moved, within the speed limit
    # the robot tracks the teleop target within about one step
    assert np.abs(state[1:, :3] - action[:-1, :3]).max() < 0.02
    assert set(np.unique(action[:, 9])) <= {0.0, 1.0} and action[:, 9].max() == 1.0  # button toggled the gripper
    item = ds[0]
    d = item["observation.images.front_depth"]
    assert d.shape == (1, 48, 64) and 0.3 < float(d.median()) < 3.0  # metres after decoding


def test_record_args_keep_the_users_depth_encoder_fields():
    from lerobot_hep.real.record import depth_encoder_flags, record_args

    ours = depth_encoder_flags()
    assert ours == {"--dataset.depth_encoder.g": "1",
                    "--dataset.depth_encoder.extra_options": '{"x265-params": "lossless=1:bframes=0"}'}
    assert record_args(["--robot.type=ur5e"]) == ["--robot.type=ur5e", *(f"{k}={v}" for k, v in ours.items())]
    mine = ["--robot.type=ur5e", "--dataset.depth_encoder.g=4"]
    assert record_args(mine) == [*mine, "--dataset.depth_encoder.extra_options="
                                        + ours["--dataset.depth_encoder.extra_options"]]
    for whole in ('--dataset.depth_encoder={"g": 4}', "--config_path=record.yaml"):  # the user's, as a whole
        assert record_args(["--robot.type=ur5e", whole]) == ["--robot.type=ur5e", whole]


@pytest.mark.parametrize("lengths, lerobot_default_first", [
    ([1, 2, 3], 0), ([3, 1, 3], 0), ([3, 3, 3], 0),
    ([20, 20, 1, 3], 2),  # --resume=true on a dataset whose first two episodes plain lerobot-record encoded
], ids=["1+2+3", "3+1+3", "3+3+3", "resumed_after_default"])
def test_short_depth_episodes_encode_append_and_decode(tmp_path, lengths, lerobot_default_first):
    """LeRobot's own encode -> append -> decode path with the recorder's depth settings: episodes of 1-3 frames,
    every frame decodes to its own depth codes, also appended to episodes LeRobot's default encoded. (With LeRobot's
    default a 1-frame episode does not encode, 1 + 2 + 3 fails; with B-frames off alone 3 + 1 + 3 and 3 + 3 + 3 lose
    frames.)"""
    from lerobot.configs.video import DepthEncoderConfig
    from lerobot.datasets.depth_utils import quantize_depth
    from lerobot.datasets.video_utils import concatenate_video_files, decode_video_frames, encode_video_frames
    from PIL import Image

    from lerobot_hep.real.record import DEPTH_ENCODER

    fps, rng = 10, np.random.default_rng(0)
    ramp = 1.0 + 0.5 * np.linspace(0, 1, 64)[None] + 0.2 * np.linspace(0, 1, 48)[:, None]  # metres
    frames, videos = [], []
    for episode, length in enumerate(lengths):
        encoder = DepthEncoderConfig() if episode < lerobot_default_first else DepthEncoderConfig(**DEPTH_ENCODER)
        images = tmp_path / f"episode_{episode}"
        images.mkdir()
        for i in range(length):  # a moving scene with sensor noise, in mm as LeRobot stores depth images
            depth_mm = np.round(1000 * (ramp + 0.1 * len(frames) + 0.01 * rng.standard_normal(ramp.shape)))
            depth_mm = depth_mm.astype(np.uint16)
            Image.fromarray(depth_mm).save(images / f"frame-{i:06d}.tiff", compression="raw")
            frames.append(quantize_depth(depth_mm, encoder.depth_min, encoder.depth_max, encoder.shift,
                                         encoder.use_log, encoder.pix_fmt, video_backend=None))
        videos.append(tmp_path / f"episode_{episode}.mp4")
        encode_video_frames(images, videos[-1], fps, encoder, overwrite=True)
    concatenate_video_files(videos, tmp_path / "camera.mp4")
    for t, codes in enumerate(frames):  # a frame that does not decode raises here
        decoded = decode_video_frames(tmp_path / "camera.mp4", [t / fps], 1e-4, backend="pyav", is_depth=True)
        # lossless: the 12-bit depth codes of that very frame (each frame 10 cm further than the one before)
        np.testing.assert_array_equal(decoded.squeeze().numpy(), codes)


@pytest.mark.slow
def test_resumed_recording_appends_episodes_and_keeps_the_saved_ones(recorded, tmp_path):
    """``--resume=true`` through the wrapper (docs/hardware.md): one more episode lands after the two saved ones,
    whose frames read back unchanged, and every depth frame of the three decodes."""
    import shutil

    root = tmp_path / "ds"
    shutil.copytree(recorded, root)
    keys = ("observation.state", "action", "observation.images.front", "observation.images.front_depth")
    before = load(root)
    saved = [{k: before[i][k] for k in keys} for i in range(len(before))]
    proc = record(root, "--resume=true", episodes=1)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ds = load(root)
    lengths = list(ds.meta.episodes["length"])
    assert ds.meta.total_episodes == 3 and len(ds) == sum(lengths) and lengths[2] >= 1, lengths
    assert lengths[:2] == list(before.meta.episodes["length"])
    for i, frame in enumerate(saved):
        for k in keys:
            torch.testing.assert_close(ds[i][k], frame[k], rtol=0, atol=0, msg=f"frame {i} {k}")
    for i in range(len(saved), len(ds)):  # a frame that does not decode raises here (FrameTimestampError)
        assert int(ds[i]["episode_index"]) == 2
        for camera in ("front", "left", "right"):
            depth = ds[i][f"observation.images.{camera}_depth"]
            assert depth.shape == (1, 48, 64) and torch.isfinite(depth).all() and 0.3 < float(depth.median()) < 3.0


@pytest.mark.slow
def test_short_episodes_are_saved_and_every_depth_frame_decodes(tmp_path, caplog):
    """Episodes of 0.3 s at 10 fps (one to three frames), where LeRobot's default depth encoder stops the recording
    or leaves depth frames that do not decode (lerobot_hep.real.record); converted, the one-frame episodes are left
    out by name (LeRobot cannot save their point-cloud statistics) and the others kept whole."""
    root = tmp_path / "ds"
    proc = record(root, episodes=4, episode_time_s=0.3)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ds = load(root)
    lengths = list(ds.meta.episodes["length"])
    assert ds.meta.total_episodes == 4 and len(ds) == sum(lengths) and max(lengths) <= 4, lengths
    for i in range(len(ds)):  # a frame that does not decode raises here (FrameTimestampError)
        for camera in ("front", "left", "right"):
            depth = ds[i][f"observation.images.{camera}_depth"]
            assert depth.shape == (1, 48, 64) and torch.isfinite(depth).all() and 0.3 < float(depth.median()) < 3.0
    from lerobot_hep.real.calibration import save_calibration
    from lerobot_hep.real.config_ur5e import UR5eConfig
    from lerobot_hep.real.sim_backends import ground_truth_calibration
    from lerobot_hep.real.to_point_cloud import convert
    from lerobot_hep.real.ur5e import UR5e

    with UR5e(UR5eConfig(backend="sim", calibration_dir=tmp_path, **SMALL_IMAGES)) as robot:
        save_calibration(ground_truth_calibration(robot.cameras), tmp_path / "calib.json")
    with caplog.at_level("WARNING", logger="lerobot_hep.real.to_point_cloud"):
        convert(root, tmp_path / "hep", tmp_path / "calib.json", 64, "local/ur5e_sim")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    converted = LeRobotDataset("local/ur5e_hep", root=tmp_path / "hep")
    kept = [n for n in lengths if n >= 2]
    assert list(converted.meta.episodes["length"]) == kept and len(converted) == sum(kept)
    skipped = [f"episode {e} of " for e, n in enumerate(lengths) if n < 2]
    assert sum(any(s in r.getMessage() for r in caplog.records) for s in skipped) == len(skipped), caplog.text


def test_convert_to_point_clouds_matches_the_sim(recorded, tmp_path):
    from lerobot_hep.real.calibration import save_calibration
    from lerobot_hep.real.config_ur5e import UR5eConfig
    from lerobot_hep.real.sim_backends import ground_truth_calibration
    from lerobot_hep.real.to_point_cloud import main as convert_main
    from lerobot_hep.real.ur5e import UR5e

    robot = UR5e(UR5eConfig(backend="sim", calibration_dir=tmp_path, **SMALL_IMAGES))
    with robot:  # same scene, same seed: the first recorded frame is this reset state
        save_calibration(ground_truth_calibration(robot.cameras), tmp_path / "calib.json")
        ref = torch.as_tensor(robot.world.scene.point_cloud(2048, torch.Generator().manual_seed(0)))
    dst = tmp_path / "hep"
    convert_main(["--src", str(recorded), "--src_repo_id", "local/ur5e_sim", "--dst", str(dst),
                  "--calibration", str(tmp_path / "calib.json"), "--num_points", "256"])
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = LeRobotDataset("local/ur5e_hep", root=dst)
    src = load(recorded)
    assert out.meta.total_episodes == src.meta.total_episodes and out.meta.total_frames == src.meta.total_frames
    assert tuple(out.meta.features["observation.point_cloud"]["shape"]) == (256, 6)
    first = out[0]
    cloud = first["observation.point_cloud"]
    assert cloud.shape == (256, 6) and bool(torch.isfinite(cloud).all())
    torch.testing.assert_close(first["observation.state"], src[0]["observation.state"])
    torch.testing.assert_close(out[len(out) - 1]["action"], src[len(src) - 1]["action"])
    d = torch.cdist(cloud[:, :3], ref[:, :3]).min(1).values
    assert float(d.mean()) < 0.01  # decoded depth + calibration reproduce the simulator's own cloud


@pytest.mark.parametrize("fault", ["--teleop.sim_disconnect_after=18",
                                   "--robot.sim_fault=connection_lost --robot.sim_fault_after=17",
                                   "--robot.sim_fault=protective_stop --robot.sim_fault_after=17",
                                   "--robot.sim_fault=stale_camera --robot.sim_fault_after=17"])
@pytest.mark.slow
def test_fault_mid_episode_keeps_saved_episodes(tmp_path, fault):
    root = tmp_path / "ds"
    age = ["--robot.max_frame_age_s=0.2"] if "stale" in fault else []
    proc = record(root, *fault.split(), *age, episodes=3)
    assert proc.returncode != 0
    err = proc.stderr
    expected = {"teleop": "TeleopDisconnectedError", "connection_lost": "ConnectionLostError",
                "protective_stop": "ProtectiveStopError", "stale_camera": "StaleFrameError"}
    assert any(v in err for k, v in expected.items() if k in fault), err[-2000:]
    # lerobot-record announces each episode by the count saved so far; the fault struck during the last one
    # announced. How many frames an episode gets depends on the machine's load (it lasts episode_time_s of wall
    # time), so the episodes are checked by index and the frames against the fault's step, not by length.
    started = [int(line.rsplit(" ", 1)[1]) for line in err.splitlines() if "Recording episode" in line]
    assert started and started == list(range(len(started))), err[-2000:]
    ds = load(root)  # the episode in progress is dropped, the complete ones before it are intact and readable
    lengths = list(ds.meta.episodes["length"])
    # no frame after the fault: it comes after 17 or 18 steps, a stale camera's once its last image, up to a step
    # older than the freeze, is older than max_frame_age_s (0.2 s): at most three more steps at 10 fps
    last_step = (18 if "teleop" in fault else 17) + (3 if "stale" in fault else 0)
    assert ds.meta.total_episodes == started[-1] >= 1 and len(ds) == sum(lengths) <= last_step
    states = np.stack([ds[i]["observation.state"].numpy() for i in range(len(ds))])
    assert np.isfinite(states).all()
    assert ds[len(ds) - 1]["observation.images.front"].shape == (3, 48, 64)


@pytest.mark.slow
def test_train_two_steps_and_roll_out(recorded, tmp_path):
    """record -> convert -> lerobot-train --policy.type=hep (2 steps) -> rollout on the sim ur5e."""
    import json
    from pathlib import Path

    from lerobot_hep.real.to_point_cloud import convert

    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from lerobot_hep.real.config_ur5e import UR5eConfig
    from lerobot_hep.real.sim_backends import ground_truth_calibration
    from lerobot_hep.real.ur5e import UR5e
    from tests.policy.test_policy import SMALL

    robot = UR5e(UR5eConfig(backend="sim", calibration_dir=tmp_path, **SMALL_IMAGES))
    with robot:
        calib = ground_truth_calibration(robot.cameras)
    n = SMALL["num_points"]
    convert(recorded, tmp_path / "hep", calib, n, src_repo_id="local/ur5e_sim")
    cfg = tmp_path / "hep_tiny.json"
    cfg.write_text(json.dumps({"policy": {"type": "hep", "push_to_hub": False,
                                          **{k: list(v) if isinstance(v, tuple) else v for k, v in SMALL.items()}}}))
    env = SUBPROCESS_ENV
    train = subprocess.run([str(Path(sys.executable).with_name("lerobot-train")), f"--config_path={cfg}",
                            "--dataset.repo_id=local/ur5e_hep", f"--dataset.root={tmp_path / 'hep'}",
                            f"--output_dir={tmp_path / 'run'}", "--steps=2", "--wandb.enable=false",
                            "--num_workers=0", "--batch_size=2", "--save_freq=2"],
                           capture_output=True, text=True, env=env, timeout=300)
    assert train.returncode == 0, train.stderr[-3000:]
    ckpt = tmp_path / "run" / "checkpoints" / "last" / "pretrained_model"
    roll = subprocess.run([sys.executable, "-m", "lerobot_hep.real.rollout", "--strategy.type=base",
                           f"--policy.path={ckpt}", "--robot.type=ur5e", "--robot.backend=sim",
                           f"--robot.calibration_dir={tmp_path / 'cal'}", *SMALL_IMAGE_FLAGS,
                           f"--robot.point_cloud_points={n}", "--task=sweep",
                           "--duration=8", "--fps=10", "--device=cpu"],
                          capture_output=True, text=True, env=env, timeout=300)
    assert roll.returncode == 0, roll.stderr[-3000:]
    line = next(x for x in roll.stderr.splitlines()[::-1] if "hep rollout summary" in x)
    summary = json.loads(line.split("hep rollout summary: ")[1])
    # the policy drove the robot (its first call is slow)
    assert summary["clouds_forwarded"] >= 3 and summary["actions_sent"] >= 3

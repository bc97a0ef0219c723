"""Deploy a HEP checkpoint on the ur5e with LeRobot's rollout engine and the robot's live point cloud.

    python -m lerobot_hep.real.rollout --strategy.type=base --policy.path=<ckpt>/pretrained_model \
        --robot.type=ur5e --robot.robot_ip=... --robot.cameras=... --robot.cell_path=calib/cell.json \
        --robot.calibration_path=calib/extrinsics.json --robot.point_cloud_points=4096 \
        --task="pick up the block" --duration=60 --fps=10

Same arguments as ``lerobot-rollout``. Why a wrapper: lerobot-rollout builds the policy input with
``build_dataset_frame``, which only forwards 1-D float features and (H, W, C) camera images, so an (N, 6) cloud never
reaches the policy. Here the *robot* fuses the cloud itself (it owns the device intrinsics and the calibration;
``UR5e.point_cloud`` = ``lerobot_hep.pointcloud.fuse_point_cloud``, the simulator's and the dataset converter's code
path) and this wrapper forwards it as ``observation.point_cloud``. Everything else (policy loading, processors,
strategies, the ur5e safety layer on every ``send_action``, teardown on Ctrl-C) is LeRobot's own.
Only the ``base`` strategy is supported (recording strategies would try to store the cloud).
"""

import json
import logging

from lerobot.configs import parser
from lerobot.rollout import RolloutConfig, build_rollout_context, create_strategy
from lerobot.rollout.configs import BaseStrategyConfig
from lerobot.utils.import_utils import register_third_party_plugins
from lerobot.utils.process import ProcessSignalHandler
from lerobot.utils.utils import init_logging

import lerobot_hep.real  # noqa: F401  (registers ur5e / spacemouse until lerobot_hep imports it itself)
from lerobot_hep.pointcloud import OBS_POINT_CLOUD


def add_point_cloud_input(ctx) -> None:
    """Make LeRobot's rollout context forward the robot's ``point_cloud`` to the policy as
    ``observation.point_cloud``."""
    robot = ctx.hardware.robot_wrapper.inner
    n = getattr(robot.config, "point_cloud_points", 0)
    if n <= 0:
        raise ValueError("set --robot.point_cloud_points=N (and --robot.calibration_path) so the robot fuses a cloud")
    # build_dataset_frame copies "image" features by key: this entry makes it pass the cloud through untouched
    ctx.data.dataset_features[OBS_POINT_CLOUD] = {"dtype": "image", "shape": (n, 6), "names": None}
    inner = ctx.processors.robot_observation_processor
    ctx.hep_clouds_forwarded = 0

    def with_cloud(obs):
        out = inner(obs)
        out[OBS_POINT_CLOUD] = obs["point_cloud"]
        ctx.hep_clouds_forwarded += 1
        return out

    ctx.processors.robot_observation_processor = with_cloud


@parser.wrap()
def rollout(cfg: RolloutConfig):
    init_logging()
    if not isinstance(cfg.strategy, BaseStrategyConfig):
        raise ValueError("lerobot_hep.real.rollout supports --strategy.type=base only")
    handler = ProcessSignalHandler(use_threads=True, display_pid=False)
    ctx = build_rollout_context(cfg, handler.shutdown_event)
    strategy = create_strategy(cfg.strategy)
    try:
        add_point_cloud_input(ctx)
        strategy.setup(ctx)
        strategy.run(ctx)
    except KeyboardInterrupt:
        logging.info("interrupted")
    finally:
        robot = ctx.hardware.robot_wrapper.inner
        steps = getattr(robot, "_steps", 0)
        strategy.teardown(ctx)  # returns to the start pose (through the safety layer) and disconnects
        summary = {"clouds_forwarded": getattr(ctx, "hep_clouds_forwarded", 0), "actions_sent": steps}
        logging.info("hep rollout summary: %s", json.dumps(summary))


def main() -> None:
    register_third_party_plugins()
    rollout()


if __name__ == "__main__":
    main()

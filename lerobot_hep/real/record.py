"""Record demonstrations on the ur5e: ``lerobot-record`` with depth videos whose every episode decodes.

    python -m lerobot_hep.real.record --robot.type=ur5e --robot.robot_ip=... --robot.cameras=... \
        --teleop.type=spacemouse --dataset.repo_id=lab/ur5e_pick --dataset.root=data/ur5e_pick \
        --dataset.fps=10 --dataset.num_episodes=50 --dataset.episode_time_s=40 --dataset.single_task="..."

Same arguments as ``lerobot-record``. Why a wrapper: LeRobot 0.6.1 encodes depth streams with lossless HEVC in
groups of two frames (``g=2``) with B-frames, and appends each episode's video to one file per camera. Short
episodes (one to three frames: one ended early, or a loop that falls behind) can break that: a 1-frame episode can
fail to encode, appending can fail in the muxer (the recording stops at ``save_episode``) or leave depth frames that
no longer decode (``FrameTimestampError`` when the dataset is read), depending on the episodes' lengths and content.
B-frames off alone still loses frames where short episodes are appended. Every depth frame its own keyframe does
not: nothing refers across an episode boundary. This wrapper sets that, still lossless (:data:`DEPTH_ENCODER`),
unless the command line sets those fields itself (:func:`record_args`); ``tests/real/test_record_convert.py``
encodes, appends and decodes such episodes with LeRobot's own functions. The price is size: in the simulated cell
(48 x 64 depth) the depth videos took about 7 times the bytes of LeRobot's default (not measured on a real sensor).
Resume with this wrapper too (``--resume=true``): its episodes append to depth videos LeRobot's default encoded,
but plain ``lerobot-record`` cannot append to the wrapper's (the muxer refuses the timestamps). RGB streams (AV1)
are LeRobot's default. Everything else, including the saved episodes' safety on a fault or Ctrl-C,
is ``lerobot-record``'s.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence

# LeRobot DepthEncoderConfig fields: each depth frame a keyframe, no B-frames, still lossless (module doc)
DEPTH_ENCODER = {"g": 1, "extra_options": {"x265-params": "lossless=1:bframes=0"}}


def depth_encoder_flags() -> dict[str, str]:
    """:data:`DEPTH_ENCODER` as ``lerobot-record`` flags: ``{"--dataset.depth_encoder.g": "1", ...}``."""
    return {f"--dataset.depth_encoder.{name}": json.dumps(value) for name, value in DEPTH_ENCODER.items()}


def record_args(argv: Sequence[str]) -> list[str]:
    """``argv`` with :func:`depth_encoder_flags` appended, each only where ``argv`` sets neither that field nor a
    config holding it (``--dataset.depth_encoder=...``, ``--dataset=...``); with ``--config_path`` nothing is added
    (the file may set them)."""
    given = {arg.split("=", 1)[0] for arg in argv if arg.startswith("--")}
    if "--config_path" in given:
        return list(argv)

    def is_set(flag: str) -> bool:
        parts = flag.split(".")
        return any(".".join(parts[:n]) in given for n in range(1, len(parts) + 1))

    return [*argv, *(f"{flag}={value}" for flag, value in depth_encoder_flags().items() if not is_set(flag))]


def main(argv: Sequence[str] | None = None) -> None:
    from lerobot.scripts.lerobot_record import main as lerobot_record  # this package registered ur5e / spacemouse

    sys.argv = ["lerobot-record", *record_args(sys.argv[1:] if argv is None else argv)]
    lerobot_record()


if __name__ == "__main__":
    main()

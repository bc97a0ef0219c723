"""Run a trained HEP in the MuJoCo UR5e suite with a plain gymnasium loop, and check its rotation symmetry.

    python examples/3_evaluate_hep.py --policy outputs/examples/hep --task pick_lift --episodes 5

``--policy`` is a folder written by ``2_train_hep.py`` or a lerobot-train checkpoint's ``pretrained_model``. Each
step: env observation -> LeRobot's ``preprocess_observation`` -> HEP's preprocessor (workspace crop, point
sampling, normalization) -> ``select_action`` (a new action chunk whenever the queue is empty) -> postprocessor ->
``env.step``. ``lerobot-eval --env.type=hep_sim`` runs the same loop over vectorized envs, with videos.

Before the rollouts, the high level's keypose ``t_high`` is predicted for the first observation and for the same
cloud rotated by 90 degrees about the workspace's vertical centre axis: HEP is SO(2)-equivariant (C4 in the CPU
preset), so the second keypose is the first one rotated, up to float rounding. ``--trace`` prints, for every chunk
the policy plans, the end effector's position and the keypose ``t_high`` it planned from (where a rollout loops or
stalls, this shows which keyframe the high level keeps choosing). Each episode also reports how far it got: how
many of the scripted expert's keyframes for the same scene its end effector passed through in order
(``lerobot_hep.sim.expert.keyframe_passing_steps``), how far its yaw was off the keyframe's as it passed each (modulo
a half turn, ``keyframe_yaw_errors``; the end prints the median for successes and failures) and what the task's
success test measured at its end
(``HEPSimEnv.outcome``, e.g. the block's distance from the goal in metres), and the end prints how many of the failed
episodes stopped after each keyframe: where they went wrong. (A policy may cut a corner past a keyframe in free
space, a pre-place above the target say; the count then stops there, so it is a lower bound on how far an episode
got.)
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from lerobot.envs.utils import preprocess_observation
from lerobot.policies.factory import make_pre_post_processors

import lerobot_hep  # noqa: F401  (registers the gymnasium ids hep_sim/<task>-v0 and --policy.type=hep)
from lerobot_hep.policy.augmentation import transform_scene
from lerobot_hep.policy.geometry import pose10_yaw
from lerobot_hep.policy.modeling_hep import HEPPolicy
from lerobot_hep.sim.expert import keyframe_passing_steps, keyframe_yaw_errors


def policy_input(preprocessor, observation: dict) -> dict:
    """One env observation (numpy, no batch axis) -> HEP's normalized batch of one."""
    return preprocessor(preprocess_observation({k: v[None] for k, v in observation.items()}))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, default=Path("outputs/examples/hep"))
    parser.add_argument("--task", default="pick_lift")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=100_000, help="first episode seed (demos use seeds from 0)")
    parser.add_argument("--trace", action="store_true", help="print each planned chunk's keypose t_high")
    args = parser.parse_args(argv)

    policy = HEPPolicy.from_pretrained(args.policy).eval()
    preprocessor, postprocessor = make_pre_post_processors(policy.config, pretrained_path=str(args.policy))
    env = gym.make(f"hep_sim/{args.task}-v0", num_points=policy.config.num_points, pixel_cameras="")

    # The symmetry check, on the first observation.
    observation, _ = env.reset(seed=args.seed)
    batch = policy_input(preprocessor, observation)
    centre = (torch.tensor(policy.config.workspace_min) + torch.tensor(policy.config.workspace_max)) / 2
    keypose = policy.predict_keypose(batch)
    # the whole scene turned: the cloud, and the state (which the high level reads with keypose_*_input)
    quarter_turn, no_shift = torch.full((1,), math.pi / 2), torch.zeros(1, 3)
    cloud, (state,), expected = transform_scene(batch["observation.point_cloud"], [batch["observation.state"][:, None]],
                                                keypose, policy.config.layout, centre, quarter_turn, no_shift)
    rotated = policy.predict_keypose({"observation.point_cloud": cloud, "observation.state": state[:, 0]})[0]
    keypose, expected = keypose[0], expected[0]
    print(f"t_high {keypose.tolist()}; of the scene rotated by 90 deg: {rotated.tolist()} "
          f"(rotated t_high differs by {1000 * (rotated - expected).norm():.3f} mm)")

    successes, passed, yaw_errors = [], [], []
    for episode in range(args.episodes):
        observation, _ = env.reset(seed=args.seed + episode)
        policy.reset()
        script = env.unwrapped.make_expert().keyframes  # the expert's plan for this scene: where progress is measured
        done, steps, info, positions, grippers, yaws = False, 0, {}, [], [], []
        while not done:
            planned_before = policy.last_keypose  # select_action replaces it whenever it plans a new chunk
            action = postprocessor(policy.select_action(policy_input(preprocessor, observation)))
            if args.trace and policy.last_keypose is not planned_before:
                print(f"  step {steps:3d}: end effector at {_cm(observation['agent_pos'][:3])}, "
                      f"planned t_high {_cm(policy.last_keypose[0])}")
            observation, _, terminated, truncated, info = env.step(action[0].numpy())
            positions.append(observation["agent_pos"][:3])
            yaws.append(float(pose10_yaw(observation["agent_pos"])))
            grippers.append(float(action[0, 9]))
            done, steps = terminated or truncated, steps + 1
        successes.append(bool(info["is_success"]))
        passing = keyframe_passing_steps(script, np.array(positions), np.array(grippers))
        passed.append(len(passing))
        yaw_errors.append(np.degrees(keyframe_yaw_errors(script, passing, np.array(yaws))))
        last = script[passed[-1] - 1].name if passed[-1] else "none"
        outcome = ", ".join(f"{k} {v:.3f}" for k, v in env.unwrapped.outcome().items())
        print(f"episode {episode} (seed {args.seed + episode}): {'success' if successes[-1] else 'failure'} "
              f"after {steps} steps, {passed[-1]} of {len(script)} keyframes passed (last: {last}; yaw off the "
              f"expert's there by {' '.join(f'{e:+.0f}' for e in yaw_errors[-1]) or '-'} deg); {outcome}")
    env.close()
    print(f"success rate on {args.task}: {sum(successes)}/{len(successes)}")
    for verdict, ok in (("successes", True), ("failures", False)):
        errors = [abs(e) for errs, s in zip(yaw_errors, successes, strict=True) if s == ok for e in errs]
        if errors:
            print(f"median yaw error at the keyframes passed, {verdict}: {np.median(errors):.0f} deg")
    stopped = [p for ok, p in zip(successes, passed, strict=True) if not ok]
    if stopped:
        names = ["none", *(k.name for k in script)]  # a task's scripts differ between scenes in positions only
        print("failed episodes by the last keyframe passed: " + ", ".join(
            f"{names[k]} {stopped.count(k)}" for k in range(len(names)) if k in stopped))


def _cm(xyz) -> str:
    return "[" + ", ".join(f"{100 * float(v):6.1f}" for v in xyz) + "] cm"


if __name__ == "__main__":
    main()

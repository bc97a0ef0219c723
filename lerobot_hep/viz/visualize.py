"""Log one episode to rerun: from a LeRobot dataset, or rolled out live in the MuJoCo suite.

    hep-visualize --dataset-root data/pick_lift --episode 0 [--policy <pretrained_model dir>] [--save ep0.rrd]
    hep-visualize --task pick_lift --seed 0                       # the scripted expert
    hep-visualize --task pick_lift --seed 0 --policy outputs/hep_cpu/checkpoints/last/pretrained_model

(``python -m lerobot_hep.viz.visualize`` is the same.) Logged on the ``frame`` timeline: the coloured point cloud,
the end-effector axes and path, commanded and measured gripper, camera images, and the keyframes HEP's training
discovers (PerAct rule, :mod:`lerobot_hep.policy.keyframes`). With ``--policy``, at every replanning step: the
keypose heatmap (voxels above the threshold, coloured by probability), its argmax and the refined keypose, and the
predicted action chunk. A dataset episode with ``--policy`` feeds the recorded observations to the policy
(open loop: the dataset's trajectory is shown next to what the policy would do); a live rollout with ``--policy``
runs lerobot-eval's own rollout loop (:mod:`lerobot_hep.viz.eval_recorder`).

Output: ``--save out.rrd`` writes a file, ``--spawn`` streams to a viewer (both may be given). With neither, a
viewer is spawned when a display is available, otherwise ``hep_<episode>.rrd`` is written in the current directory
(view it elsewhere with ``rerun file.rrd``).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from lerobot_hep.pointcloud import UR5E_WORKSPACE_MAX, UR5E_WORKSPACE_MIN, camera_names
from lerobot_hep.viz import rerun_log as rl

SIM_WORKSPACE = (UR5E_WORKSPACE_MIN, UR5E_WORKSPACE_MAX)  # the UR5e suite's box (without importing the sim)


def load_policy(pretrained_dir: str | Path, device: str = "cpu"):
    """``(policy, preprocessor, postprocessor)`` of a checkpoint's ``pretrained_model`` dir, on ``device``."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import make_pre_post_processors

    import lerobot_hep.policy  # noqa: F401  (registers the config and the point-cloud processor step)
    from lerobot_hep.policy.modeling_hep import HEPPolicy

    config = PreTrainedConfig.from_pretrained(str(pretrained_dir))
    config.device = device
    policy = HEPPolicy.from_pretrained(str(pretrained_dir), config=config).eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(pretrained_dir),
                                         preprocessor_overrides={"device_processor": {"device": device}})
    return policy, pre, post


def _progress(iterable, total: int, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="frame", disable=not enabled, leave=False)


# ------------------------------------------------------------------------------------------------ dataset episodes
def training_keyframe_rule(root: str | Path, config=None):
    """The ``KeyframeRule`` HEP's training uses on the dataset at ``root`` under ``config`` (default: ``HEPConfig``'s
    defaults): where the demos disagree, the pause threshold or periodic keyframes training chooses
    (``KeyframeTable``), so the keyframes shown are the ones the training targets are built from."""
    from lerobot_hep.policy.configuration_hep import HEPConfig
    from lerobot_hep.policy.keyframes import KeyframeTable

    config = config if config is not None else HEPConfig(device="cpu")
    return KeyframeTable.from_dataset_root(root, **config.keyframe_table_options).rule


def log_dataset_episode(rec, root: str | Path, episode: int = 0, repo_id: str | None = None, policy=None,
                        preprocessor=None, postprocessor=None, progress: bool = True, blueprint: bool = True,
                        **heatmap_kwargs) -> dict:
    """Log episode ``episode`` of the LeRobot dataset at ``root``.

    Static: the whole state path (``world/trajectory/state``), the action targets (``world/trajectory/action``)
    and the discovered keyframes; per frame: cloud, EE pose, gripper, images, and (with ``policy``) its plans.
    Returns ``{"frames", "keyframes", "replans"}``.
    """
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(root)
    ds = LeRobotDataset(repo_id or f"local/{root.name}", root=root, episodes=[episode])
    n = len(ds)
    if n == 0:
        raise ValueError(f"episode {episode} of {root} has no frames")
    cams = list(ds.meta.camera_keys)
    workspace = (policy.config.workspace_min, policy.config.workspace_max) if policy is not None else SIM_WORKSPACE
    rl.log_setup(rec, *workspace, cameras=[c.split(".")[-1] for c in cams], blueprint=blueprint)
    # Low-dimensional columns straight from the table: no video decoding for the static overview.
    states = torch.stack([torch.as_tensor(s) for s in ds.hf_dataset["observation.state"]]).numpy()
    actions = torch.stack([torch.as_tensor(a) for a in ds.hf_dataset["action"]]).numpy()
    rule = training_keyframe_rule(root, policy.config if policy is not None else None)
    keyframes, keyposes = rl.episode_keyframes(states, actions, rule)
    rl.log_text(rec, f"keyframes: keyframe_still_tolerance={rule.still_tolerance:g} m/step, "
                     f"keyframe_max_gap={rule.max_gap} (the rule HEP's training uses on this dataset)")
    rl.log_trajectory(rec, states, "world/trajectory/state", static=True)
    rl.log_trajectory(rec, actions, "world/trajectory/action", colour=(255, 200, 60), static=True)
    rl.log_keyframes(rec, keyframes, keyposes)
    recorder = None
    if policy is not None:
        from lerobot_hep.viz.eval_recorder import PolicyRecorder

        policy.reset()
        recorder = PolicyRecorder(rec, policy, postprocessor, log_observations=False, manage_time=False,
                                  **heatmap_kwargs).attach()
    try:
        for t in _progress(range(n), n, f"episode {episode}", progress):
            frame = ds[t]
            rl.set_frame(rec, t)
            images = {c.split(".")[-1]: frame[c] for c in cams}
            rl.log_observation(rec, cloud=frame["observation.point_cloud"], state=frame["observation.state"],
                               action=frame["action"], images=images)
            if recorder is not None:
                obs = {"observation.point_cloud": frame["observation.point_cloud"],
                       "observation.state": frame["observation.state"]}
                with torch.no_grad():
                    policy.select_action(preprocessor(obs) if preprocessor is not None else obs)
    finally:
        if recorder is not None:
            recorder.detach()
    return {"frames": n, "keyframes": keyframes, "replans": recorder.replans if recorder else 0}


# ------------------------------------------------------------------------------------------------ live rollouts
def sim_env_kwargs(num_points: int = 1024, max_steps: int | None = None, **extra) -> dict:
    kwargs = {"num_points": num_points, **extra}
    if max_steps is not None:
        kwargs["episode_length"] = max_steps
    return kwargs


def log_expert_rollout(rec, task: str, seed: int = 0, max_steps: int | None = None, num_points: int = 1024,
                       progress: bool = True, blueprint: bool = True, **env_kwargs) -> dict:
    """Roll the task's scripted expert out in the sim (``gym.make("hep_sim/<task>-v0")``) and log every frame.

    The episode runs to the end of the expert's script (or ``max_steps``), not to the first success, so the whole
    demonstration is shown. Returns ``{"frames", "success", "keyframes", "expert_keyframes"}``.
    """
    import gymnasium as gym

    from lerobot_hep.sim.registration import SUITE

    kwargs = sim_env_kwargs(num_points, max_steps, terminate_on_success=False, **env_kwargs)
    env = gym.make(SUITE.gym_id(task), **kwargs)
    try:
        obs, _ = env.reset(seed=seed)
        expert = env.unwrapped.make_expert()
        steps = min(len(expert), env.unwrapped._max_episode_steps)
        rl.log_setup(rec, *SIM_WORKSPACE, cameras=list(obs.get("pixels", {})), blueprint=blueprint)
        rl.log_text(rec, f"{task} seed {seed}: {env.unwrapped.task_description} (scripted expert, {steps} steps)")
        states, actions, success = [], [], False
        for t in _progress(range(steps), steps, f"{task} expert", progress):
            action = expert.act()
            states.append(obs["agent_pos"])
            actions.append(action)
            rl.set_frame(rec, t)
            rl.log_observation(rec, cloud=obs["point_cloud"], state=obs["agent_pos"], action=action,
                               images=obs.get("pixels"), path=np.stack(states)[:, :3])
            rl.log_trajectory(rec, action[None, :3], "world/target")
            obs, _, terminated, truncated, info = env.step(action)
            success = bool(info["is_success"])
            rl.log_scalar(rec, "success", float(success))
            if terminated or truncated:
                break
        keyframes, keyposes = rl.episode_keyframes(np.stack(states), np.stack(actions))
        rl.log_keyframes(rec, keyframes, keyposes)
        rl.log_text(rec, f"success={success}; discovered keyframes {keyframes}; "
                         f"expert keyframes {list(expert.keyframe_steps)}")
        return {"frames": len(states), "success": success, "keyframes": keyframes,
                "expert_keyframes": list(expert.keyframe_steps)}
    finally:
        env.close()


def log_policy_rollout(rec, policy, preprocessor, postprocessor, task: str, seed: int = 0,
                       max_steps: int | None = None, num_points: int | None = None, blueprint: bool = True,
                       **heatmap_kwargs) -> dict:
    """One episode of ``policy`` in the sim through lerobot-eval's loop, with heatmaps and plans logged.

    Returns ``{"frames", "success", "replans", "replan_frames", "keyframes"}`` (keyframes of the executed path).
    """
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.envs.utils import close_envs

    from lerobot_hep.sim.config import HEPSimEnvConfig
    from lerobot_hep.viz.eval_recorder import record_eval

    env_cfg = HEPSimEnvConfig(task=task, num_points=num_points or policy.config.num_points, episode_length=max_steps)
    envs = make_env(env_cfg, n_envs=1)
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy.config)
    rl.log_setup(rec, policy.config.workspace_min, policy.config.workspace_max,
                 cameras=list(camera_names(env_cfg.pixel_cameras)), blueprint=blueprint)
    try:
        info, recorder = record_eval(rec, envs, policy, preprocessor, postprocessor, env_pre, env_post,
                                     n_episodes=1, start_seed=seed, **heatmap_kwargs)
    finally:
        close_envs(envs)
    successes = [s for task in info.get("per_task", []) for s in task["metrics"]["successes"]]
    success = bool(successes[0]) if successes else False
    rl.log_text(rec, f"{task} seed {seed}: policy success={success}, {recorder.frame} steps, "
                     f"{recorder.replans} replans")
    return {"frames": recorder.frame, "success": success, "replans": recorder.replans,
            "replan_frames": recorder.replan_frames, "keyframes": recorder.last_keyframes}


# ------------------------------------------------------------------------------------------------ CLI
def default_output(args) -> Path:
    if args.dataset_root:
        return Path(f"hep_{Path(args.dataset_root).name}_ep{args.episode}.rrd")
    return Path(f"hep_{args.task}_seed{args.seed}{'_policy' if args.policy else '_expert'}.rrd")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hep-visualize", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--dataset-root", help="LeRobot dataset directory")
    src.add_argument("--task", help="sim task (lerobot_hep.sim.registration.TASK_NAMES): live rollout")
    p.add_argument("--episode", type=int, default=0, help="dataset episode index")
    p.add_argument("--repo-id", default=None, help="dataset repo id (default local/<root name>)")
    p.add_argument("--seed", type=int, default=0, help="sim episode seed")
    p.add_argument("--policy", default=None, help="checkpoint pretrained_model dir (default: the scripted expert)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--max-steps", type=int, default=None, help="cap on the live episode length")
    p.add_argument("--num-points", type=int, default=None, help="sim cloud size (default 1024 / the policy's)")
    p.add_argument("--threshold", type=float, default=None, help="absolute probability a drawn voxel exceeds")
    p.add_argument("--relative-threshold", type=float, default=0.02, help="else: fraction of the max probability")
    p.add_argument("--save", default=None, help="write the recording to this .rrd file")
    p.add_argument("--spawn", action="store_true", help="stream to a rerun viewer")
    p.add_argument("--no-progress", action="store_true")
    return p


def run(argv: list[str] | None = None) -> dict:
    """Parse ``argv`` (the CLI of :func:`main`), log the episode, return its summary dict."""
    args = build_parser().parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    spawn = args.spawn or (args.save is None and rl.display_available())
    save = Path(args.save) if args.save else (None if spawn else default_output(args))
    name = f"hep_{Path(args.dataset_root).name}_ep{args.episode}" if args.dataset_root else f"hep_{args.task}"
    heatmap_kwargs = dict(threshold=args.threshold, relative_threshold=args.relative_threshold)
    policy = pre = post = None
    if args.policy:
        policy, pre, post = load_policy(args.policy, args.device)
    rec = rl.open_recording(name, save=save, spawn=spawn)
    try:
        if args.dataset_root:
            summary = log_dataset_episode(rec, args.dataset_root, args.episode, args.repo_id, policy, pre, post,
                                          progress=not args.no_progress, **heatmap_kwargs)
        elif policy is not None:
            summary = log_policy_rollout(rec, policy, pre, post, args.task, args.seed, args.max_steps,
                                         args.num_points, **heatmap_kwargs)
        else:
            summary = log_expert_rollout(rec, args.task, args.seed, args.max_steps, args.num_points or 1024,
                                         progress=not args.no_progress)
    finally:
        rl.close_recording(rec)
    where = f"wrote {save} (open with: rerun {save})" if save else "streamed to the viewer"
    print(f"[hep-visualize] {summary.get('frames')} frames, keyframes {summary.get('keyframes')}"
          + (f", {summary['replans']} replans" if summary.get("replans") else "")
          + (f", success={summary['success']}" if "success" in summary else "") + f"; {where}", file=sys.stderr)
    return summary


def main(argv: list[str] | None = None) -> None:
    """``hep-visualize`` (console scripts exit with main's return value, so it returns nothing)."""
    run(argv)


if __name__ == "__main__":
    main()

"""Run an env's scripted expert (:class:`lerobot_hep.envs.expert.Expert`) for one episode and collect it (used by
generate, the benchmarks and the tests); any :class:`lerobot_hep.envs.base.PointCloudEnv` works."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Episode:
    """One expert rollout. ``T`` frames; frame ``t`` pairs observation ``o_t`` with the action ``a_t`` taken in it.

    point_cloud (T, N, 6) float32, state (T, D) float32 (the env's ``agent_pos``; pose10 of the TCP + measured
    gripper in the UR5e suite, D = 10), action (T, D) float32 (absolute target in the same layout), images
    {camera: (T, H, W, 3) uint8}, success (bool, at the end of the script), keyframe_steps (the expert's keyframe
    indices: end of each hold), seed.
    """

    seed: int
    task: str
    point_cloud: np.ndarray
    state: np.ndarray
    action: np.ndarray
    images: dict[str, np.ndarray] = field(default_factory=dict)
    success: bool = False
    keyframe_steps: list[int] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.action)


def run_expert_episode(env, seed: int, record: bool = True) -> Episode:
    """Reset ``env`` (an unwrapped :class:`PointCloudEnv`, ``terminate_on_success=False`` recommended) with ``seed``
    and run its expert to the end of the script (capped at the env's step limit), or until the expert reports
    ``done`` (closed-loop experts that stop once the task is solved)."""
    obs, _ = env.reset(seed=seed)
    expert = env.make_expert()
    clouds, states, actions, images = [], [], [], {c: [] for c in obs.get("pixels", {})}
    success = False
    for _ in range(min(len(expert), env._max_episode_steps)):
        action = expert.act()
        if record:
            clouds.append(obs["point_cloud"])
            states.append(obs["agent_pos"])
            actions.append(action)
            for c, img in obs.get("pixels", {}).items():
                images[c].append(img)
        obs, _, terminated, truncated, info = env.step(action)
        success = bool(info["is_success"])
        if terminated or truncated or getattr(expert, "done", False):
            break
    def stack(xs, shape, dt):
        return np.stack(xs) if xs else np.zeros((0, *shape), dt)

    n = env.num_points
    state_shape, action_shape = env.observation_space["agent_pos"].shape, env.action_space.shape
    return Episode(
        seed=int(seed),
        task=env.task,
        point_cloud=stack(clouds, (n, 6), np.float32),
        state=stack(states, state_shape, np.float32),
        action=stack(actions, action_shape, np.float32),
        images={c: np.stack(v) for c, v in images.items() if v},
        success=success,
        keyframe_steps=[k for k in expert.keyframe_steps if k < len(actions)],
    )


def main(argv=None) -> None:
    """``python -m lerobot_hep.envs.demos --suite metaworld --tasks reach-v3,push-v3 --episodes 10``: the scripted
    experts' success rate (seeds from ``--seed``; success as the env reports it at the episode's end)."""
    import argparse
    import time

    from lerobot_hep.envs.suites import SUITES, get_suite

    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument("--suite", default="sim", choices=list(SUITES))
    p.add_argument("--tasks", default=None, help="comma-separated (default: all of the suite's)")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument("--num-points", type=int, default=1024)
    a = p.parse_args(argv)
    suite = get_suite(a.suite)
    env_class = suite.env_class()
    for task in [t.strip() for t in (a.tasks or ",".join(suite.tasks)).split(",") if t.strip()]:
        env = env_class(task, num_points=a.num_points, pixel_cameras="", terminate_on_success=False)
        t0, wins, lengths = time.time(), 0, []
        try:
            for seed in range(a.seed, a.seed + a.episodes):
                ep = run_expert_episode(env, seed)
                wins += ep.success
                lengths.append(len(ep))
        finally:
            env.close()
        print(f"{task}: {wins}/{a.episodes} successes, mean length {np.mean(lengths):.0f} steps, "
              f"{(time.time() - t0) / a.episodes:.1f} s/episode", flush=True)


if __name__ == "__main__":
    main()

"""View HEP's keypose heatmaps during evaluation: lerobot-eval's own rollout loop with a rerun recorder attached.

    python -m lerobot_hep.viz.eval_recorder --rrd outputs/eval_heatmaps.rrd \\
        --policy.path=outputs/hep_cpu/checkpoints/last/pretrained_model \\
        --env.type=hep_sim --env.task=pick_lift --eval.n_episodes=3 --eval.batch_size=1 [--policy.device=cpu]

Every argument other than ``--rrd``, ``--spawn``, ``--threshold``, ``--relative-threshold`` is lerobot-eval's
(parsed by LeRobot's own config parser into its ``EvalPipelineConfig``). The episodes run through
``lerobot.scripts.lerobot_eval.eval_policy_all`` (the function lerobot-eval calls), so seeds, env wrappers,
processors and success counting are exactly lerobot-eval's; ``eval_info.json`` goes to ``--output_dir`` as usual
(videos are not rendered: use lerobot-eval for those). With ``--eval.batch_size > 1`` the first env of each batch
is recorded.

The policy never imports this package: :class:`PolicyRecorder` observes one policy *instance* by wrapping its
public ``reset``, ``select_action`` and ``predict_action_chunk`` methods (the class is left untouched,
:meth:`PolicyRecorder.detach` restores the instance). It logs, on the ``frame`` timeline (plus ``episode`` and
``step``), what the policy was given (cloud after the preprocessor's crop, end-effector pose, images) and, at every
replanning step, the heatmap the high level computed for that very plan (``policy.last_keypose_heatmap``, not
recomputed), the keypose (``policy.last_keypose``) and its planned yaw where the high level learns one
(``policy.last_keypose_yaw``), and the predicted chunk after the postprocessor. At each episode end the keyframes
of the executed trajectory are logged.
"""

from __future__ import annotations

import argparse
import json
import sys
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
from lerobot.utils.constants import OBS_IMAGES, OBS_STATE

from lerobot_hep.pointcloud import OBS_POINT_CLOUD
from lerobot_hep.viz import rerun_log as rl

IMAGE_PREFIX = f"{OBS_IMAGES}."
_WRAPPED = ("reset", "select_action", "predict_action_chunk")


class PolicyRecorder:
    """Log a HEP policy's inputs and plans to a rerun recording while something else drives it.

    Args:
        rec: the ``rerun.RecordingStream``.
        policy: a :class:`~lerobot_hep.policy.modeling_hep.HEPPolicy` (anything with the same methods and the
            ``last_keypose_heatmap`` / ``last_keypose`` of its last plan).
        postprocessor: the policy's output pipeline; applied to the logged chunk and actions (gripper in [0, 1]).
        env_index: which batch element is logged.
        log_observations: log the policy's input at every ``select_action`` and the executed path's keyframes at
            each episode end (off when the caller logs the episode, e.g. a dataset replay: then only the plans and
            ``plots/policy_gripper_command`` are logged).
        manage_time: set the ``frame`` / ``episode`` / ``step`` timelines itself (off when the caller sets time).
        threshold, relative_threshold, max_voxels: heatmap selection (:func:`rerun_log.heatmap_voxels`).
    Use as a context manager (``with PolicyRecorder(...) as r:``) or call :meth:`attach` / :meth:`detach`.
    """

    def __init__(self, rec, policy, postprocessor=None, *, env_index: int = 0, log_observations: bool = True,
                 manage_time: bool = True, threshold: float | None = None, relative_threshold: float = 0.02,
                 max_voxels: int = 4096):
        self.rec, self.policy, self.post = rec, policy, postprocessor
        self.env_index = env_index
        self.log_observations, self.manage_time = log_observations, manage_time
        self.heatmap_kwargs = dict(threshold=threshold, relative_threshold=relative_threshold, max_voxels=max_voxels)
        cfg = policy.config
        self.workspace_min, self.workspace_max = tuple(cfg.workspace_min), tuple(cfg.workspace_max)
        self.keyframe_rule = getattr(cfg, "keyframe_rule", None)
        self.frame = 0  # global, across episodes
        self.episode = 0
        self.step = 0  # within the episode
        self.replans = 0
        self.replan_frames: list[int] = []
        self.heatmaps: list[rl.HeatmapVoxels] = []  # kept small: only the drawn voxels
        self._states: list[np.ndarray] = []
        self._actions: list[np.ndarray] = []
        self.last_keyframes: list[int] = []
        self._originals: dict[str, Any] = {}

    # --- attach / detach ---------------------------------------------------------------------------------------------
    def attach(self) -> PolicyRecorder:
        if self._originals:
            return self
        p = self.policy
        self._originals = {name: getattr(p, name) for name in _WRAPPED}
        p.reset, p.select_action, p.predict_action_chunk = self._reset, self._select_action, self._predict_action_chunk
        return self

    def detach(self) -> None:
        if not self._originals:
            return
        self.finish_episode()
        for name in _WRAPPED:
            self.policy.__dict__.pop(name, None)  # the class's methods show through again
        self._originals = {}

    def __enter__(self) -> PolicyRecorder:
        return self.attach()

    def __exit__(self, *exc) -> None:
        self.detach()

    # --- episode bookkeeping -------------------------------------------------------------------------------------
    def finish_episode(self, success: bool | None = None) -> list[int]:
        """Log the keyframes of the executed trajectory (and the outcome); returns their step indices."""
        keyframes: list[int] = []
        if len(self._states) >= 2 and self.log_observations:  # else the policy did not drive the episode
            states, actions = np.stack(self._states), np.stack(self._actions)
            keyframes, keyposes = rl.episode_keyframes(states, actions, self.keyframe_rule)
            rl.log_keyframes(self.rec, keyframes, keyposes, static=False)
            rl.log_text(self.rec, f"episode {self.episode}: {len(states)} steps, {self.replans} replans so far, "
                                  f"keyframes at {keyframes}" + ("" if success is None else f", success={success}"))
            self.last_keyframes = keyframes
        self._states, self._actions = [], []
        return keyframes

    def _reset(self):
        if self.step > 0:
            self.finish_episode()
            self.episode += 1
        self.step = 0
        return self._originals["reset"]()

    # --- wrapped methods -----------------------------------------------------------------------------------------
    def _row(self, x) -> np.ndarray:
        """The logged batch element of a tensor or array, as numpy."""
        x = x.detach().cpu().float().numpy() if hasattr(x, "detach") else np.asarray(x)
        return x[self.env_index] if x.ndim >= 2 else x

    def _post(self, action):
        return self.post(action) if self.post is not None else action

    def _select_action(self, batch, *args, **kwargs):
        if self.manage_time:
            rl.set_frame(self.rec, self.frame, episode=self.episode, step=self.step)
        if self.step == 0 and self.episode > 0 and self.log_observations:
            rl.clear(self.rec, "world/keyframes")
        state = self._row(batch[OBS_STATE][:, -1] if batch[OBS_STATE].dim() == 3 else batch[OBS_STATE])
        self._states.append(state)
        if self.log_observations:
            images = {k[len(IMAGE_PREFIX):]: self._row(v) for k, v in batch.items() if k.startswith(IMAGE_PREFIX)}
            rl.log_observation(self.rec, cloud=self._row(batch[OBS_POINT_CLOUD]), state=state, images=images,
                               path=np.stack(self._states)[:, :3])
        action = self._originals["select_action"](batch, *args, **kwargs)
        executed = self._row(self._post(action))
        self._actions.append(executed)
        # When the caller logs the episode (a dataset replay), the policy's command is a separate signal.
        rl.log_scalar(self.rec, "gripper_command" if self.log_observations else "policy_gripper_command",
                      float(executed[-1]))
        self.frame += 1
        self.step += 1
        return action

    def _predict_action_chunk(self, batch, *args, **kwargs):
        import torch

        chunk = self._originals["predict_action_chunk"](batch, *args, **kwargs)
        heat = self.policy.last_keypose_heatmap
        if heat is not None:
            yaw = self.policy.last_keypose_yaw  # (B,): one per env, so _row's batch rule does not apply
            vox = rl.log_heatmap(self.rec, self._row(heat), self.workspace_min, self.workspace_max,
                                 keypose=self._row(self.policy.last_keypose),
                                 keypose_yaw=None if yaw is None else float(yaw[self.env_index]), **self.heatmap_kwargs)
            self.heatmaps.append(vox)
        steps = torch.stack([self._post(chunk[:, i]) for i in range(chunk.shape[1])], dim=1)
        rl.log_action_chunk(self.rec, self._row(steps))
        self.replans += 1
        self.replan_frames.append(self.frame)
        return chunk


def record_eval(rec, envs, policy, preprocessor, postprocessor, env_preprocessor, env_postprocessor,
                n_episodes: int, start_seed: int | None, **recorder_kwargs) -> tuple[dict, PolicyRecorder]:
    """Run lerobot-eval's ``eval_policy_all`` over ``envs`` (``make_env``'s ``{suite: {id: VectorEnv}}``) with a
    :class:`PolicyRecorder` attached; returns lerobot's info dict and the recorder."""
    import torch
    from lerobot.scripts.lerobot_eval import eval_policy_all

    policy.eval()
    with PolicyRecorder(rec, policy, postprocessor, **recorder_kwargs) as recorder, torch.no_grad():
        info = eval_policy_all(envs=envs, policy=policy, env_preprocessor=env_preprocessor,
                               env_postprocessor=env_postprocessor, preprocessor=preprocessor,
                               postprocessor=postprocessor, n_episodes=n_episodes, max_episodes_rendered=0,
                               videos_dir=None, start_seed=start_seed, max_parallel_tasks=1)
        overall = info.get("overall", {})
        recorder.finish_episode()
    successes = [bool(x) for task in info.get("per_task", []) for x in task["metrics"]["successes"]]
    summary = {k: v for k, v in overall.items() if not isinstance(v, list)}
    rl.log_text(rec, f"lerobot eval: {json.dumps(summary)}; per-episode success {successes}")
    return info, recorder


def _evaluate(cfg, rrd: str | None, spawn: bool, heatmap_kwargs: dict) -> dict:
    """``lerobot_eval.eval_main`` with the recorder attached (same factories, same order)."""
    import torch
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.envs.utils import close_envs
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.utils.device_utils import get_safe_torch_device
    from lerobot.utils.random_utils import set_seed

    device = get_safe_torch_device(cfg.policy.device, log=True)
    set_seed(cfg.seed)
    envs = make_env(cfg.env, n_envs=cfg.eval.batch_size, use_async_envs=cfg.eval.use_async_envs,
                    trust_remote_code=cfg.trust_remote_code)
    policy = make_policy(cfg=cfg.policy, env_cfg=cfg.env, rename_map=cfg.rename_map)
    policy.eval()
    pre, post = make_pre_post_processors(
        policy_cfg=cfg.policy, pretrained_path=cfg.policy.pretrained_path,
        preprocessor_overrides={"device_processor": {"device": str(policy.config.device)},
                                "rename_observations_processor": {"rename_map": cfg.rename_map}},
    )
    env_pre, env_post = make_env_pre_post_processors(env_cfg=cfg.env, policy_cfg=cfg.policy)
    out_dir = Path(cfg.output_dir)
    rrd_path = Path(rrd) if rrd else (None if spawn else out_dir / "heatmaps.rrd")
    rec = rl.open_recording("lerobot_hep_eval", save=rrd_path, spawn=spawn)
    cams = [k[len(IMAGE_PREFIX):] for k in getattr(policy.config, "image_features", {}) or {}]
    rl.log_setup(rec, policy.config.workspace_min, policy.config.workspace_max, cameras=cams or ["front"])
    try:
        with torch.autocast(device_type=device.type) if cfg.policy.use_amp else nullcontext():
            info, recorder = record_eval(rec, envs, policy, pre, post, env_pre, env_post, cfg.eval.n_episodes,
                                         cfg.seed, **heatmap_kwargs)
    finally:
        close_envs(envs)
        rl.close_recording(rec)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "eval_info.json").write_text(json.dumps(info, indent=2))
    overall = info.get("overall", {})
    print(f"[eval_recorder] pc_success={overall.get('pc_success')} over {overall.get('n_episodes')} episodes; "
          f"{recorder.replans} replans logged" + (f" to {rrd_path} (open with: rerun {rrd_path})" if rrd_path else ""))
    return info


def run(argv: list[str] | None = None) -> dict:
    """The CLI of :func:`main` on ``argv``; returns lerobot's eval info dict."""
    p = argparse.ArgumentParser(
        description="lerobot-eval with HEP's keypose heatmaps recorded to rerun; other arguments go to lerobot-eval",
        add_help=False)
    p.add_argument("--rrd", default=None, help="output .rrd (default <output_dir>/heatmaps.rrd unless --spawn)")
    p.add_argument("--spawn", action="store_true", help="stream to a rerun viewer (needs a display)")
    p.add_argument("--threshold", type=float, default=None, help="absolute probability a drawn voxel exceeds")
    p.add_argument("--relative-threshold", type=float, default=0.02, help="else: fraction of the max probability")
    p.add_argument("--max-voxels", type=int, default=4096)
    p.add_argument("--recorder-help", action="store_true", help="show this help (--help shows lerobot-eval's)")
    ns, rest = p.parse_known_args(sys.argv[1:] if argv is None else argv)
    if ns.recorder_help:
        p.print_help()
        return {}

    from lerobot.configs import parser
    from lerobot.configs.eval import EvalPipelineConfig
    from lerobot.utils.import_utils import register_third_party_plugins
    from lerobot.utils.utils import init_logging

    import lerobot_hep.sim.config  # noqa: F401  (registers --env.type=hep_sim; no mujoco import)

    init_logging()
    register_third_party_plugins()
    heatmap_kwargs = dict(threshold=ns.threshold, relative_threshold=ns.relative_threshold,
                          max_voxels=ns.max_voxels)

    def run(cfg, **_):
        return _evaluate(cfg, ns.rrd, ns.spawn, heatmap_kwargs)

    # LeRobot's parser reads sys.argv (EvalPipelineConfig.__post_init__ too) and the first argument's annotation.
    run.__annotations__ = {"cfg": EvalPipelineConfig}
    saved = sys.argv
    sys.argv = [saved[0] if saved else "eval_recorder", *rest]
    try:
        return parser.wrap()(run)()
    finally:
        sys.argv = saved


def main(argv: list[str] | None = None) -> None:
    """``python -m lerobot_hep.viz.eval_recorder`` (see the module docstring)."""
    run(argv)


if __name__ == "__main__":
    main()

"""The registry of simulated suites: what the demo generator, the CLIs and the benchmarks need to know about each.

A suite registers itself when its package is imported (``lerobot_hep.sim`` and ``lerobot_hep.metaworld`` do it in
their ``registration`` module; importing ``lerobot_hep`` imports both), so this layer never imports a suite. Its
env class is named by a ``"module:Class"`` string and imported on demand, because importing an env imports mujoco.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

import gymnasium as gym


@dataclass(frozen=True)
class Suite:
    """One simulated suite.

    ``name``: the ``--suite`` of ``python -m lerobot_hep.envs.generate``; ``package``: the package whose import
    registers the suite (LeRobot imports it as the env config's ``package_name``); ``env_type``: the LeRobot env type
    (``--env.type``), also the gymnasium namespace (ids ``<env_type>/<task>-v0``) and the prefix of local dataset
    repo ids; ``env_class_path``: ``"module:Class"`` of its :class:`lerobot_hep.envs.base.PointCloudEnv`;
    ``tasks``: its task names; ``preset``: the CPU preset HEP trains it with (``lerobot_hep/configs/<preset>.json``);
    ``title``: a human name for tables and help texts; ``env_options``: keyword arguments its env accepts beyond
    :class:`~lerobot_hep.envs.base.PointCloudEnv`'s (generation options only some suites have).
    """

    name: str
    package: str
    env_type: str
    env_class_path: str
    tasks: tuple[str, ...]
    preset: str
    title: str
    env_options: tuple[str, ...] = ()

    def gym_id(self, task: str) -> str:
        return f"{self.env_type}/{task}-v0"

    def env_class(self) -> type:
        """The env class (imports it, and so mujoco)."""
        module, name = self.env_class_path.split(":")
        return getattr(importlib.import_module(module), name)

    def register_gym_envs(self) -> None:
        """Register ``<env_type>/<task>-v0`` for every task (idempotent; nothing is imported until ``gym.make``)."""
        module, name = self.env_class_path.split(":")
        for task in self.tasks:
            if self.gym_id(task) not in gym.registry:
                # No max_episode_steps here: the env truncates itself (its task's limit or ``episode_length``) and
                # exposes ``_max_episode_steps``; lerobot-eval passes ``max_episode_steps`` to gym.make as well.
                gym.register(id=self.gym_id(task), entry_point=f"{module}:{name}", kwargs={"task": task})


SUITES: dict[str, Suite] = {}


def register_suite(suite: Suite) -> Suite:
    """Add ``suite`` to :data:`SUITES` and register its gymnasium ids; returns it."""
    SUITES[suite.name] = suite
    suite.register_gym_envs()
    return suite


def get_suite(name: str) -> Suite:
    """The suite called ``name`` (ValueError listing the registered ones otherwise)."""
    try:
        return SUITES[name]
    except KeyError:
        raise ValueError(f"unknown suite {name!r}; available: {list(SUITES)}") from None


def suite_of(task: str) -> Suite:
    """The suite that has ``task`` (ValueError listing every suite's tasks otherwise)."""
    for suite in SUITES.values():
        if task in suite.tasks:
            return suite
    known = "; ".join(f"{s.title}: {list(s.tasks)}" for s in SUITES.values())
    raise ValueError(f"unknown task {task!r}; {known}")

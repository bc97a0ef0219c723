"""The interface every scripted expert offers to :func:`lerobot_hep.envs.demos.run_expert_episode`."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Expert(Protocol):
    """A scripted demonstrator for the episode its env is in (made by ``env.make_expert()`` right after ``reset``).

    ``act()`` returns the next absolute action in the env's action layout; ``len(expert)`` is its step budget;
    ``keyframe_steps`` lists the indices of the actions that end a keyframe (recorded with the demos; HEP finds its
    own keyframes in the data). An expert that stops once the task is solved also has a ``done`` attribute.
    """

    keyframe_steps: list[int]

    def act(self) -> np.ndarray: ...

    def __len__(self) -> int: ...

"""TempoBench tasks as gymnasium environments.

``import tempowam`` registers ``tempowam/<task>-v0`` for every task of the suite
(``tempowam.TempoBench.tasks()``)::

    env = gymnasium.make("tempowam/pick_place-v0", setting="randomized")
    state, info = env.reset(seed=7)
    state, reward, terminated, truncated, info = env.step(np.zeros(5, np.float32))

The observation is the state vector (float32 [16]), the action float32 [5] (``dx, dy, dz, dyaw,
gripper``, each clipped to [-1, 1] by the simulation), and ``info`` holds ``stage``, ``hard``,
``success``, ``step``, ``task``, ``setting``, ``instruction``, ``t_bar`` and ``max_steps``. An episode
is ``terminated`` on success or failure and ``truncated`` at the task's step limit. Physics runs in
Rust, with the GIL released; ``tempowam.Executor.run_episode`` drives such an environment natively
(``native_of``) when nothing but gymnasium's passive wrappers surround it.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from tempowam._native import TempoBench

__all__ = ["TempoBenchEnv", "native_of", "register_all"]

#: The wrappers ``gymnasium.make`` adds that change nothing an episode does.
PASSIVE_WRAPPERS = (gymnasium.wrappers.OrderEnforcing, gymnasium.wrappers.PassiveEnvChecker)


class TempoBenchEnv(gymnasium.Env):
    """A TempoBench task (``task``) in a setting (``clean`` or ``randomized``)."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, task: str, setting: str = "clean") -> None:
        #: The Rust environment (``tempowam.TempoBench``).
        self.native = TempoBench(task, setting)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.native.state_dim,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.native.action_dim,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Starts an episode; ``seed=None`` draws the next seed from the environment's generator."""
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**63))
        return self.native.reset(seed)

    def step(self, action):
        """Applies one action: ``(state, reward, terminated, truncated, info)``."""
        return self.native.step(action)


def native_of(env: Any) -> TempoBench | None:
    """The ``TempoBench`` inside ``env`` when only passive gymnasium wrappers surround it, else None."""
    while isinstance(env, gymnasium.Wrapper):
        if type(env) not in PASSIVE_WRAPPERS:
            return None
        env = env.env
    return env.native if isinstance(env, TempoBenchEnv) else None


def register_all() -> None:
    """Registers ``tempowam/<task>-v0`` for every TempoBench task (once per process)."""
    for task in TempoBench.tasks():
        env_id = f"tempowam/{task}-v0"
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=TempoBenchEnv, kwargs={"task": task})

"""A Gymnasium environment that flies the whole swarm with stacked actions (centralised baselines).

    from herdsim.envs.gym_env import register_envs
    register_envs()
    env = gymnasium.make("herdsim/Aggregate-v0", n_drones=10)           # point mass by default
    env = gymnasium.make("herdsim/Track-v0", backend="mujoco", n_drones=10)
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from herdsim.envs.benchmark.tasks import REWARD_TERMS, TERMINATION_CAUSES
from herdsim.envs.core import CoreBackedEnv, SingleWorldCore
from herdsim.envs.pettingzoo_env import VERSION, checked_config, has_bool
from herdsim.envs.swarm_env import SwarmEnvConfig, check_seed

ENV_IDS = {"aggregate": f"herdsim/Aggregate-v{VERSION}", "track": f"herdsim/Track-v{VERSION}",
           "mission": f"herdsim/Mission-v{VERSION}"}
"""Registered Gymnasium ids by task."""


class HerdGymEnv(CoreBackedEnv, gymnasium.Env):
    """Drone swarm (Sun, Gu & Lü 2024) controlled as one agent. Version 0.

    The same core, spaces and terms as :class:`~herdsim.envs.pettingzoo_env.HerdParallelEnv`, stacked:

    **Action**: float32 Box ``(n, act_dim)``, one row per drone (the per-drone action of the parallel env;
    ``acceleration``: (ax, ay) m/s² in ±``max_acceleration``).

    **Observation**: float32 Box ``(n, obs_dim)``, one row per drone in the layout of
    :class:`~herdsim.controllers.observation_layout.ObservationLayout`; rows of lost drones are zero.

    **Reward**: the mean over the drones that acted of the per-drone reward; ``info["reward_terms"]``
    holds the same mean of each named term (they sum to the reward).

    **Episode end**: ``terminated`` as soon as any drone terminates by a crash, a collision or leaving the
    arena (``info["termination_causes"]`` counts them), since a centralised controller answers for the
    whole swarm; a scheduled failure (``failures``) is not its doing: the failed drone drops out (its
    observation rows become zero) and the episode goes on. ``truncated`` at ``episode_seconds``.
    ``info["metrics"]`` on the last step. Stepping on after ``terminated`` or ``truncated`` raises
    ``RuntimeError`` (call ``reset()``), as the parallel env does once its ``agents`` are gone.

    Bad actions (wrong shape, non-real or bool values, NaN / inf unless ``invalid_actions="clip"``) raise
    ``ValueError`` and change nothing; so does a seed that is not an integer >= 0.

    **Arguments**: the fields of :class:`~herdsim.envs.swarm_env.SwarmEnvConfig`, or ``config=``.

    **Version history**: v0 — first release.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, config: SwarmEnvConfig | None = None, **kwargs: Any) -> None:
        self.config = SwarmEnvConfig.from_kwargs(checked_config(config), **kwargs)
        self.core = SingleWorldCore(self.config)
        self.render_mode = self.config.render_mode
        self.metadata = {**type(self).metadata, "render_fps": self.config.control_rate_hz}
        n = self.core.n
        self._ended = False
        self.observation_space = spaces.Box(np.tile(self.core.obs_low, (n, 1)),
                                            np.tile(self.core.obs_high, (n, 1)), dtype=np.float32)
        self.action_space = spaces.Box(np.tile(self.core.action_low, (n, 1)),
                                       np.tile(self.core.action_high, (n, 1)), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        if seed is not None:
            seed = check_seed("reset(seed)", seed)
        elif self._np_random is None and self.config.seed is not None:
            seed = self.config.seed
        super().reset(seed=seed)
        obs, info = self.core.reset(self.np_random)
        self._ended = False
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self._ended:
            raise RuntimeError("step() called on an ended episode (terminated or truncated): call reset() first")
        if type(action) is not np.ndarray and has_bool(action):  # NumPy would take True as 1.0
            raise ValueError("actions must hold real numbers (int or float), got bools")
        result = self.core.step(action)
        weights = result.acted / max(int(np.count_nonzero(result.acted)), 1)  # the mean over the drones that acted
        info: dict[str, Any] = {
            "reward_terms": dict(zip(REWARD_TERMS, (result.terms @ weights).tolist(), strict=True)),
            "termination_causes": {c: int(np.count_nonzero(result.causes[c])) for c in TERMINATION_CAUSES},
            **result.info,
        }
        reward = float(result.reward @ weights)
        ended = (result.terminated & ~result.causes["failure"]).any()  # a hardware failure is not the policy's
        self._ended = bool(ended or result.truncated or not (result.acted & ~result.terminated).any())
        return result.obs, reward, bool(ended), bool(result.truncated), info



def register_envs() -> None:
    """Register ``herdsim/Aggregate-v0``, ``herdsim/Track-v0`` and ``herdsim/Mission-v0`` (idempotent).

    Each defaults to the point-mass backend; pass ``backend="mujoco"`` (or any config field) to
    ``gymnasium.make``.
    """
    for task, env_id in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="herdsim.envs.gym_env:HerdGymEnv",
                               vector_entry_point="herdsim.envs.vector_env:HerdVectorEnv", kwargs={"task": task})

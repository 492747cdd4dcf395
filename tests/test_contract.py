"""A contract over everything registered (in the style of dm_control's ``suite_test``).

Every task × backend × scripted policy, through the batched core with several worlds: it resets, steps,
stays finite and inside its spaces, keeps lost drones' rows zero, and is deterministic per seed (the
same seeds give the same episodes, other seeds other ones). Episodes are short (the task's timeline is
not the point here); the MuJoCo rows use few drones.
"""

from __future__ import annotations

import numpy as np
import pytest

from herdsim.controllers.policies import SCRIPTED_POLICIES
from herdsim.envs.core import SwarmCore
from herdsim.envs.swarm_env import BACKENDS, SwarmEnvConfig
from herdsim.envs.tasks import REWARD_TERMS, TASKS

SIZES = {"pointmass": (3, 8, 40), "mujoco": (2, 4, 15)}
"""Per backend: worlds, drones per world, control steps."""


def episode(backend: str, task: str, policy_name: str, seeds: list[int]) -> dict[str, np.ndarray]:
    _, n, steps = SIZES[backend]
    core = SwarmCore(SwarmEnvConfig(backend=backend, task=task, n_drones=n, episode_seconds=steps / 50.0),
                     n_worlds=len(seeds))
    policies = [SCRIPTED_POLICIES[policy_name]() for _ in seeds]
    obs, _ = core.reset([np.random.default_rng(s) for s in seeds])
    frames, rewards, states = [obs], [], [core.state()]
    for _ in range(steps):
        views = [core.view(w) for w in range(len(seeds))]
        actions = np.stack([p(obs[w], views[w]) for w, p in enumerate(policies)])
        result = core.step(actions)
        obs = result.obs
        frames.append(obs)
        rewards.append(result.reward)
        states.append(core.state())
        assert result.terms.shape == (len(REWARD_TERMS), len(seeds), n)
        np.testing.assert_allclose(result.terms.sum(axis=0), result.reward)
        assert not obs[~core.alive].any(), "a lost drone's observation row must be zero"
        if result.ended.any():
            break
    return {"obs": np.array(frames), "reward": np.array(rewards), "state": np.array(states), "core": core}


@pytest.mark.parametrize("policy_name", list(SCRIPTED_POLICIES))
@pytest.mark.parametrize("task", list(TASKS))
@pytest.mark.parametrize("backend", BACKENDS)
def test_every_task_backend_and_scripted_policy(backend, task, policy_name):
    worlds = SIZES[backend][0]
    run = episode(backend, task, policy_name, list(range(worlds)))
    core = run["core"]
    obs, reward, state = run["obs"], run["reward"], run["state"]
    assert obs.dtype == np.float32 and np.isfinite(obs).all()
    assert np.all(obs >= core.obs_low) and np.all(obs <= core.obs_high)
    assert np.isfinite(reward).all() and reward.max() <= 0.0  # every term is a penalty
    low, high = core.state_bounds()
    assert np.isfinite(state).all() and np.all(state >= low) and np.all(state <= high)
    assert not np.array_equal(obs[0, 0], obs[0, 1]), "worlds of different seeds must start differently"
    again = episode(backend, task, policy_name, list(range(worlds)))
    np.testing.assert_array_equal(again["obs"], obs)
    np.testing.assert_array_equal(again["reward"], reward)

"""A contract over everything registered (in the style of dm_control's ``suite_test``).

Every task × backend × scripted policy, through the batched core with several worlds: it resets, steps,
stays finite and inside its spaces, keeps lost drones' rows zero, and is deterministic per seed (the
same seeds give the same episodes, other seeds other ones). Episodes are short (the task's timeline is
not the point here); the MuJoCo rows use few drones.
"""

from __future__ import annotations

import numpy as np
import pytest

from herdsim.controllers.policies import SCRIPTED_POLICIES, scripted_policy
from herdsim.envs.benchmark.tasks import REWARD_TERMS, TASKS, RewardParams
from herdsim.envs.core import SwarmCore
from herdsim.envs.swarm_env import BACKENDS, SwarmEnvConfig

SIZES = {"pointmass": (3, 8, 40), "mujoco": (2, 4, 15)}
"""Per backend: worlds, drones per world, control steps."""


def episode(backend: str, task: str, policy_name: str, seeds: list[int]) -> dict[str, np.ndarray]:
    _, n, steps = SIZES[backend]
    core = SwarmCore(SwarmEnvConfig(backend=backend, task=task, n_drones=n, episode_seconds=steps / 50.0),
                     n_worlds=len(seeds))
    policies = [scripted_policy(policy_name, core.config.spec) for _ in seeds]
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
    assert np.isfinite(reward).all() and reward.max() <= RewardParams().alive  # penalties ≤ 0 plus the alive bonus
    low, high = core.state_bounds()
    assert np.isfinite(state).all() and np.all(state >= low) and np.all(state <= high)
    assert not np.array_equal(obs[0, 0], obs[0, 1]), "worlds of different seeds must start differently"
    again = episode(backend, task, policy_name, list(range(worlds)))
    np.testing.assert_array_equal(again["obs"], obs)
    np.testing.assert_array_equal(again["reward"], reward)


def test_scripted_policies_are_built_with_the_envs_constants():
    """One spec (r_b, r_s, m, a_max): the policies the harness makes for an env never disagree with it."""
    from herdsim.controllers.base import PAPER
    from herdsim.envs.core import SingleWorldCore
    from herdsim.scripts.bench.episode import make_policy

    config = SwarmEnvConfig(n_drones=6, sensing_range=10.0, n_sectors=8)
    assert (config.spec.r_s, config.spec.n_sectors, config.spec.a_max) == (10.0, 8, PAPER.a_max)
    policy = make_policy("shepherding", SingleWorldCore(config), seed=0)
    assert policy.params.r_s == 10.0 and policy.layout.n_sectors == 8
    olfati = make_policy("olfati", SingleWorldCore(config), seed=0)
    assert olfati.controller.params.r == 10.0
    assert scripted_policy("earlier_law", config.spec).controller.params.r_comm == 10.0

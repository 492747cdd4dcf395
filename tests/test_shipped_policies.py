"""Every shipped checkpoint is a named bench policy that loads weights-only, acts deterministically and drives
the core (which clips an action mean beyond the ±a_max box, as SB3 clips its deterministic actions)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from herdsim.controllers.learned import SHIPPED, load_policy, shipped_path
from herdsim.envs.core import SingleWorldCore
from herdsim.envs.swarm_env import SwarmEnvConfig
from herdsim.scripts.bench.grid import SHIPPED_POLICIES


def test_the_bench_names_every_shipped_checkpoint():
    assert set(SHIPPED_POLICIES) == set(SHIPPED)


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_checkpoint_acts_within_the_box_and_deterministically(name):
    policy = load_policy(shipped_path(name), name)
    core = SingleWorldCore(SwarmEnvConfig(n_drones=10))
    obs, _ = core.reset(np.random.default_rng(0))
    policy.reset(core.view())
    first = policy(obs, core.view())
    assert first.shape == (10, core.act_dim) and np.isfinite(first).all()
    assert np.abs(first).max() > 1e-3, "the policy does not act at all on a spread-out start"
    np.testing.assert_array_equal(policy(obs, core.view()), first)
    step = core.step(first)
    assert np.isfinite(step.obs).all() and step.acted.all()
    core.close()

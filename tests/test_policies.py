"""Batched policies and the observation layout: the scripted shepherding policy, reading only each drone's
local observation, must act exactly as the ShepherdingController does from the full state."""

from __future__ import annotations

import numpy as np
import pytest

from herdsim.controllers.base import SwarmState
from herdsim.controllers.earlier_law import EarlierLawController
from herdsim.controllers.graph import line_of_sight, metric_graph
from herdsim.controllers.negotiation import VirtualCentre
from herdsim.controllers.observation_layout import ObservationLayout, build_observations
from herdsim.controllers.olfati import OlfatiController
from herdsim.controllers.policies import (
    SCRIPTED_POLICIES,
    ControllerPolicy,
    EarlierLawPolicy,
    OlfatiPolicy,
    Policy,
    RandomPolicy,
    ShepherdingPolicy,
)
from herdsim.controllers.shepherding import ShepherdingController
from herdsim.envs.core import SingleWorldCore
from herdsim.envs.swarm_env import SwarmEnvConfig


def test_layout_slices_are_contiguous_named_and_views():
    layout = ObservationLayout()
    assert layout.size == 41
    stops = [s.stop for s in layout.slices.values()]
    starts = [s.start for s in layout.slices.values()]
    assert starts == [0, *stops[:-1]]
    obs = np.arange(3 * 41, dtype=np.float32).reshape(3, 41)
    rel = layout.get(obs, "sector_rel_pos")
    assert rel.shape == (3, 6, 2) and np.shares_memory(rel, obs)
    assert rel[1, 2, 1] == obs[1, layout.slices["sector_rel_pos"].start + 5]
    low, high = layout.bounds()
    assert low[layout.slices["herding"]][0] == 0.0 and high[layout.slices["sector_present"]].max() == 1.0
    assert ObservationLayout(8).size == 3 + 1 + 6 + 8 * 5 + 1


def test_build_observations_matches_a_per_drone_loop(rng):
    n, m = 40, 6
    p = rng.uniform(-12, 12, (n, 2))
    v3 = np.column_stack([rng.normal(size=(n, 2)), rng.normal(size=n)])
    centre = VirtualCentre(rng.normal(size=(n, 2)), rng.normal(size=(n, 2)), rng.normal(size=(n, 2)))
    alive = np.ones(n, bool)
    alive[[3, 17]] = False
    z_err = rng.normal(size=n)
    graph = metric_graph(p, 8.4)
    keep = alive[graph.i] & alive[graph.j]
    graph = graph.subset(np.flatnonzero(keep))
    los, herding = line_of_sight(graph, m)
    layout = ObservationLayout(m)
    obs = build_observations(layout, v3, z_err, centre, p, los, herding, alive)
    for i in range(n):
        expect = np.zeros(layout.size)
        if alive[i]:
            parts = {"velocity": v3[i], "altitude_error": [z_err[i]], "centre_offset": centre.p_hat[i] - p[i],
                     "centre_velocity": centre.v_hat[i] - v3[i, :2], "centre_acceleration": centre.a_hat[i],
                     "herding": [herding[i]]}
            for name, value in parts.items():
                expect[layout.slices[name]] = value
            rel = np.zeros((m, 2))
            relv = np.zeros((m, 2))
            present = np.zeros(m)
            for j in range(n):
                d = p[j] - p[i]
                if j == i or not alive[j] or np.hypot(*d) >= 8.4:
                    continue
                k = int(np.mod(np.arctan2(d[1], d[0]), 2 * np.pi) // (2 * np.pi / m))
                if not present[k] or np.hypot(*d) < np.hypot(*rel[k]):
                    rel[k], relv[k], present[k] = d, v3[j, :2] - v3[i, :2], 1.0
            expect[layout.slices["sector_rel_pos"]] = rel.ravel()
            expect[layout.slices["sector_rel_vel"]] = relv.ravel()
            expect[layout.slices["sector_present"]] = present
        np.testing.assert_allclose(obs[i], expect, rtol=1e-6, atol=1e-6)
    assert obs.dtype == np.float32


@pytest.mark.parametrize(("backend", "task", "n", "steps"), [
    ("pointmass", "aggregate", 20, 200), ("pointmass", "track", 20, 200),
    ("mujoco", "track", 8, 100),
])
def test_shepherding_policy_from_observations_equals_the_controller(backend, task, n, steps):
    config = SwarmEnvConfig(backend=backend, n_drones=n, task=task)
    core = SingleWorldCore(config)
    obs, _ = core.reset(np.random.default_rng(11))
    policy = ShepherdingPolicy()
    controller = ShepherdingController(negotiation=config.negotiation_params)
    view = core.view()
    controller.reset(SwarmState(view.positions, view.velocities, view.time),
                     informed=view.informed if view.reference else None, reference=view.reference)
    worst, largest = 0.0, 0.0
    for _ in range(steps):
        view = core.view()
        expected = controller(SwarmState(view.positions, view.velocities, view.time), view.dt)
        actions = policy(obs)
        worst = max(worst, float(np.abs(actions - expected).max()))
        largest = max(largest, float(np.abs(expected).max()))
        obs = core.step(actions).obs
    assert largest > 1.0  # the law was exercised (start-up transient), not a swarm at rest
    assert worst < 1e-4 * largest  # float32 observations, otherwise identical
    assert core.alive.all()


def test_shepherding_policy_aggregates_and_beats_random():
    """Scripted shepherding on 20 point masses: one compact component, far higher return than random."""
    returns = {}
    for name in ("shepherding", "random"):
        core = SingleWorldCore(SwarmEnvConfig(n_drones=20, task="aggregate", episode_seconds=20.0))
        rng = np.random.default_rng(0)
        obs, _ = core.reset(rng)
        policy = ShepherdingPolicy() if name == "shepherding" else RandomPolicy(
            core.action_low, core.action_high, core.n, rng)
        total = 0.0
        while True:
            step = core.step(policy(obs))
            obs, total = step.obs, total + float(step.reward[step.acted].sum()) / core.n
            if step.truncated or not core.alive.any():
                break
        returns[name] = total
        if name == "shepherding":
            final = step.info["metrics"]
            assert final["components"] == 1.0 and final["alive"] == 20.0
            assert final["m2"] < 8.0 and final["min_distance"] > 1.0
    assert returns["shepherding"] > 5 * returns["random"]  # both negative


def test_controller_policies_equal_their_controllers_on_the_view(rng):
    core = SingleWorldCore(SwarmEnvConfig(n_drones=15, task="track"))
    obs, _ = core.reset(np.random.default_rng(3))
    for policy, law in ((OlfatiPolicy(), OlfatiController()), (EarlierLawPolicy(), EarlierLawController())):
        view = core.view()
        policy.reset(view)
        state = SwarmState(view.positions, view.velocities, view.time)
        law.reset(state)
        np.testing.assert_allclose(policy(obs, view), law(state, view.dt), rtol=1e-6, atol=1e-5)
        with pytest.raises(ValueError, match="SwarmView"):
            policy(obs)


def test_controller_policy_skips_dead_drones():
    core = SingleWorldCore(SwarmEnvConfig(n_drones=10))
    obs, _ = core.reset(np.random.default_rng(0))
    core.alive[[2, 5]] = False
    view = core.view()
    policy = ControllerPolicy(OlfatiController())
    policy.reset(view)
    u = policy(obs, view)
    assert u.shape == (10, 2) and np.all(u[[2, 5]] == 0.0) and np.abs(u[view.alive]).max() > 0


def test_random_policy_is_seeded_and_in_bounds():
    low, high = np.array([-5.0, -5.0]), np.array([5.0, 5.0])
    a = RandomPolicy(low, high, 50, np.random.default_rng(4))(np.zeros((50, 41)))
    b = RandomPolicy(low, high, 50, np.random.default_rng(4))(np.zeros((50, 41)))
    assert a.shape == (50, 2) and a.dtype == np.float32 and np.array_equal(a, b)
    assert a.min() >= -5.0 and a.max() <= 5.0 and a.std() > 2.0


def test_every_scripted_policy_has_the_batched_call_shape():
    core = SingleWorldCore(SwarmEnvConfig(n_drones=8))
    obs, _ = core.reset(np.random.default_rng(1))
    for name, factory in SCRIPTED_POLICIES.items():
        policy = factory()
        assert isinstance(policy, Policy)
        policy.reset(core.view())
        actions = policy(obs, core.view())
        assert actions.shape == (8, 2) and actions.dtype == np.float32 and np.isfinite(actions).all(), name


def test_env_card_observation_table_matches_the_layout():
    """The slices printed in the env card are the layout's (docs cannot drift from the code)."""
    import re

    from herdsim.envs.pettingzoo_env import HerdParallelEnv

    rows = re.findall(r"^\s+(\w+)\s+\[(\d+):(\d+)\]", HerdParallelEnv.__doc__, flags=re.MULTILINE)
    documented = {name: slice(int(a), int(b)) for name, a, b in rows}
    assert documented == ObservationLayout().slices

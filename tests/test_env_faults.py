"""Robustness inside the RL environments (issue 6): sensing noise and field of view in the observations,
drone failures that terminate agents with cause "failure", and failed MuJoCo drones that fall."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test, parallel_seed_test

from herdsim.controllers.policies import ShepherdingPolicy
from herdsim.controllers.sensing import SensingParams
from herdsim.envs.benchmark.faults import FailureSchedule, RandomFailures
from herdsim.envs.benchmark.tasks import TERMINATION_CAUSES, TerminationParams
from herdsim.envs.core import SingleWorldCore
from herdsim.envs.pettingzoo_env import parallel_env
from herdsim.envs.swarm_env import SwarmEnvConfig

NOISE = SensingParams(position_noise=0.2, velocity_noise=0.2, self_position_noise=0.3, self_velocity_noise=0.4)


def zeros(penv) -> dict[str, np.ndarray]:
    return {a: np.zeros(2, np.float32) for a in penv.agents}


def shepherd(penv, obs: dict[str, np.ndarray], policy: ShepherdingPolicy) -> dict[str, np.ndarray]:
    """The scripted shepherding law on the live agents' observations."""
    agents = list(obs)
    actions = policy(np.stack([obs[a] for a in agents]))
    return dict(zip(agents, actions, strict=True))


# ------------------------------------------------------------------------------------------------
# sensing


def test_sensing_noise_reaches_the_observation_with_its_spread():
    """At reset the drones rest and p̂ = p, so the noisy own velocity and the centre offset are pure noise."""
    penv = parallel_env(n_drones=50, sensing=NOISE)
    obs, _ = penv.reset(seed=0)
    layout = penv.core.layout
    stacked = np.stack(list(obs.values())).astype(float)
    velocity = layout.get(stacked, "velocity")
    np.testing.assert_allclose(np.std(velocity[:, :2]), 0.4, rtol=0.2)  # self_velocity_noise
    assert np.all(velocity[:, 2] == 0.0)  # the vertical channel is not sensed with noise
    np.testing.assert_allclose(np.std(layout.get(stacked, "centre_offset")), 0.3, rtol=0.2)  # p̂ − (p + noise)
    rel_vel = layout.get(stacked, "sector_rel_vel")[layout.get(stacked, "sector_present") > 0]
    np.testing.assert_allclose(np.std(rel_vel), 0.2, rtol=0.2)  # everybody at rest: measured v_j − v_i is noise
    exact, _ = parallel_env(n_drones=50).reset(seed=0)
    assert np.all(layout.get(np.stack(list(exact.values())), "sector_rel_vel") == 0.0)


def test_sensing_is_seeded_by_the_episode_and_exact_sensing_changes_nothing():
    def run(seed: int, **config) -> list[np.ndarray]:
        penv = parallel_env(n_drones=10, **config)
        obs, _ = penv.reset(seed=seed)
        policy, frames = ShepherdingPolicy(), [np.stack(list(obs.values()))]
        for _ in range(20):
            obs, *_ = penv.step(shepherd(penv, obs, policy))
            frames.append(np.stack(list(obs.values())))
        return frames

    noisy = run(3, sensing=NOISE)
    np.testing.assert_array_equal(np.stack(noisy), np.stack(run(3, sensing=NOISE)))  # same seed, same episode
    assert not np.array_equal(noisy[-1], run(4, sensing=NOISE)[-1])
    plain = run(3)
    assert not np.array_equal(noisy[0], plain[0])
    np.testing.assert_array_equal(np.stack(run(3, sensing=SensingParams())), np.stack(plain))  # ideal: no draws


def test_measured_view_carries_the_own_state_noise_of_the_observation():
    core = SingleWorldCore(SwarmEnvConfig(n_drones=30, sensing=NOISE))
    obs, _ = core.reset(np.random.default_rng(0))
    true, measured = core.view(), core.view(measured=True)
    np.testing.assert_allclose(np.std(measured.positions - true.positions), 0.3, rtol=0.2)
    np.testing.assert_array_equal(core.layout.get(obs, "velocity")[:, :2], measured.velocities.astype(np.float32))
    plain = SingleWorldCore(SwarmEnvConfig(n_drones=30))
    plain.reset(np.random.default_rng(0))
    np.testing.assert_array_equal(plain.view(measured=True).positions, true.positions)


def test_field_of_view_hides_the_neighbours_behind():
    """A 180° field of view around the heading +x: nothing is ever seen in the sectors 120°–240°."""
    fov = SensingParams(field_of_view=math.pi)
    penv = parallel_env(n_drones=20, sensing=fov)
    plain = parallel_env(n_drones=20)
    obs, _ = penv.reset(seed=1)
    ref, _ = plain.reset(seed=1)
    get = penv.core.layout.get
    present = get(np.stack(list(obs.values())), "sector_present")
    seen_all_round = get(np.stack(list(ref.values())), "sector_present")
    assert seen_all_round[:, 2:4].sum() > 10 and present[:, 2:4].sum() == 0
    assert present[:, [0, 5]].sum() == seen_all_round[:, [0, 5]].sum()  # straight ahead: all still seen
    assert penv.core.herding.sum() > plain.core.herding.sum()  # half-blind drones think they are on the edge


def test_pettingzoo_checkers_with_sensing_and_failures():
    config = {"n_drones": 8, "episode_seconds": 2.0, "sensing": NOISE,
              "failures": FailureSchedule.at(0.3, [1, 6])}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parallel_api_test(parallel_env(**config), num_cycles=200)
        parallel_seed_test(lambda: parallel_env(**config), num_cycles=60)


# ------------------------------------------------------------------------------------------------
# failures


def test_failed_drones_leave_for_good_with_cause_failure():
    penv = parallel_env(n_drones=10, failures=FailureSchedule.at(0.5, [2, 7]), episode_seconds=2.0,
                        metrics_every=10)
    penv.reset(seed=0)
    failed_at, frozen = None, None
    for step in range(1, 101):
        _, rewards, terminations, truncations, infos = penv.step(zeros(penv))
        ended = sorted(a for a, done in terminations.items() if done)
        if step < 25:
            assert ended == [] and len(penv.agents) == 10
        elif step == 25:  # t = 0.5 s: the first control step ending at the failure time
            failed_at = step
            assert ended == ["drone_2", "drone_7"]
            assert all(infos[a]["termination_cause"] == "failure" for a in ended)
            assert all(infos[a]["reward_terms"]["termination"] == 0.0 for a in ended)  # not the policy's doing
            frozen = penv.core.backend.positions()[[2, 7]].copy()
        else:
            assert ended == [] and "drone_2" not in penv.agents and "drone_7" not in penv.agents
            assert "drone_2" not in rewards and "drone_7" not in infos
            graph = penv.core.context.graph
            assert not np.isin([2, 7], graph.i).any() and not np.isin([2, 7], graph.j).any()
            np.testing.assert_array_equal(penv.core.backend.positions()[[2, 7]], frozen)  # at rest for good
        if "metrics" in infos.get("drone_0", {}):
            expect = (0.0, 10.0) if step < 25 else (2.0, 8.0)
            assert (infos["drone_0"]["metrics"]["failed"], infos["drone_0"]["metrics"]["alive"]) == expect
        if all(truncations.values()):
            break
    assert failed_at == 25 and len(penv.agents) == 0 and step == 100


def test_a_failure_does_not_end_the_centralised_gym_episode():
    """The Gym env ends on a crash or collision (the controller's doing), not on a scheduled failure."""
    import gymnasium as gym

    from herdsim.envs.gym_env import register_envs

    register_envs()
    env = gym.make("herdsim/Aggregate-v0", n_drones=10, failures=FailureSchedule.at(0.1, [3]), episode_seconds=1.0)
    env.reset(seed=0)
    causes, ended = [], False
    while not ended:
        obs, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape, np.float32))
        causes.append(info["termination_causes"]["failure"])
        assert not terminated
        ended = truncated
    assert sum(causes) == 1  # drone 3 failed once, at 0.1 s, and the episode ran to its time limit
    assert not obs.reshape(10, -1)[3].any()  # the failed drone's observation rows are zero
    env.close()


def test_random_failures_are_drawn_per_episode_from_its_generator():
    config = SwarmEnvConfig(n_drones=20, failures=RandomFailures(0.2, time=1.0))
    core = SingleWorldCore(config)
    core.reset(np.random.default_rng(5))
    first = np.flatnonzero(np.isfinite(core.fail_time))
    core.reset(np.random.default_rng(5))
    again = np.flatnonzero(np.isfinite(core.fail_time))
    core.reset(np.random.default_rng(6))
    other = np.flatnonzero(np.isfinite(core.fail_time))
    assert first.size == 4 and np.array_equal(first, again) and not np.array_equal(first, other)
    assert np.all(core.fail_time[other] == 1.0)


def test_ten_percent_failures_leave_the_shepherding_swarm_one_component():
    """n = 20, 2 random drones fail at 5 s of 20: the 18 others stay one connected, collision-free swarm."""
    penv = parallel_env(n_drones=20, failures=RandomFailures(0.1, time=5.0), episode_seconds=20.0,
                        metrics_every=25)
    obs, _ = penv.reset(seed=0)
    policy, causes, snapshots = ShepherdingPolicy(), [], []
    while penv.agents:
        obs, _, terminations, _, infos = penv.step(shepherd(penv, obs, policy))
        causes += [infos[a]["termination_cause"] for a, done in terminations.items() if done]
        if infos and "metrics" in next(iter(infos.values())):
            snapshots.append((penv.core.time, next(iter(infos.values()))["metrics"]))
    assert causes == ["failure", "failure"]
    assert len(snapshots) == 40
    assert all(m["components"] == 1.0 for _, m in snapshots)
    assert all(m["alive"] == (18.0 if t >= 5.0 else 20.0) for t, m in snapshots)
    assert snapshots[-1][1]["min_distance"] > 1.0 and snapshots[-1][1]["failed"] == 2.0


def test_a_failed_drone_never_collides_with_the_live_swarm():
    """drone_1 flies onto the spot where drone_0 failed and sits there: no collision, it stays in the game."""
    penv = parallel_env(n_drones=3, failures=FailureSchedule.at(0.02, [0]),
                        termination=TerminationParams(collision_distance=1.0), episode_seconds=8.0)
    penv.reset(seed=2)
    penv.step(zeros(penv))
    assert penv.agents == ["drone_1", "drone_2"]
    wreck = penv.core.backend.positions()[0, :2]
    closest = np.inf
    while penv.agents:
        p, v = penv.core.backend.positions()[1, :2], penv.core.backend.velocities()[1, :2]
        actions = zeros(penv)
        actions["drone_1"] = np.clip(1.0 * (wreck - p) - 1.5 * v, -4, 4).astype(np.float32)
        _, _, terminations, _, _ = penv.step(actions)
        assert not any(terminations.values())
        closest = min(closest, float(np.linalg.norm(penv.core.backend.positions()[1, :2] - wreck)))
    assert closest < 0.05


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"sensing": 0.1}, "SwarmEnvConfig.sensing"),
        ({"failures": 0.1}, "SwarmEnvConfig.failures"),
        ({"failures": FailureSchedule.at(1.0, [3, 12])}, "SwarmEnvConfig.failures"),  # drone_12 of 10
        ({"failures": RandomFailures(0.9)}, "SwarmEnvConfig.failures"),  # 9 of 10 fail
        ({"failures": FailureSchedule.at(1.0, range(9))}, "SwarmEnvConfig.failures"),
    ],
)
def test_invalid_robustness_options_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        parallel_env(n_drones=10, **kwargs)


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: RandomFailures(1.0), "RandomFailures.fraction"),
        (lambda: RandomFailures(-0.1), "RandomFailures.fraction"),
        (lambda: RandomFailures(0.1, time=float("nan")), "RandomFailures.time"),
        (lambda: SensingParams(position_noise=-0.1), "SensingParams.position_noise"),
    ],
)
def test_invalid_failure_and_sensing_parameters_name_the_field(make, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        make()


def test_termination_causes_are_exclusive_for_failures():
    assert TERMINATION_CAUSES[-1] == "failure"
    from herdsim.controllers.graph import metric_graph
    from herdsim.envs.benchmark.tasks import terminations

    xy = np.array([[0.0, 0.0], [0.3, 0.0], [5.0, 0.0]])
    graph = metric_graph(xy, 8.4)
    alive, failing = np.ones(3, bool), np.array([True, False, False])
    causes = terminations(xy, np.zeros(3), np.zeros(3, bool), alive, graph, TerminationParams(), failing)
    assert causes["failure"].tolist() == [True, False, False]
    assert causes["collision"].tolist() == [False, True, False]  # its partner still collided


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.sampled_from([1, 2, 9, 50, 300]),
       spread=st.sampled_from([1.0, 30.0, 250.0]), collision=st.sampled_from([0.0, 0.5, 3.0]),
       enabled=st.booleans(), failures=st.booleans(), broken=st.booleans())
def test_termination_kernel_equals_the_numpy_oracle(seed, n, spread, collision, enabled, failures, broken):
    """Random swarms (dead drones, coincident pairs, drones outside the arena or above the ceiling, NaN states)."""
    from oracles.termination_numpy import terminations as oracle

    from herdsim.controllers.graph import metric_graph
    from herdsim.envs.benchmark.tasks import terminations
    from herdsim.envs.core import without

    rng = np.random.default_rng(seed)
    xy, z = rng.uniform(-spread, spread, (n, 2)), rng.uniform(0.0, 120.0, n)
    if n >= 2:
        xy[1], z[1] = xy[0], z[0]
    if broken:
        xy[rng.random(n) < 0.1] = np.nan
    alive, crashed = rng.random(n) < 0.8, rng.random(n) < 0.1
    graph = without(metric_graph(np.where(np.isnan(xy), 1e9, xy), 8.4), alive)  # the live drones' graph
    failing = rng.random(n) < 0.2 if failures else None
    params = TerminationParams(collision_distance=collision, enabled=enabled)
    got = terminations(xy, z, crashed, alive, graph, params, failing)
    want = oracle(xy, z, crashed, alive, graph, params, failing)
    assert list(got) == list(want) == list(TERMINATION_CAUSES)
    for cause in TERMINATION_CAUSES:
        np.testing.assert_array_equal(got[cause], want[cause], err_msg=cause)


# ------------------------------------------------------------------------------------------------
# MuJoCo: a failed drone falls


def test_failed_mujoco_drone_falls_while_the_others_hover():
    penv = parallel_env(backend="mujoco", n_drones=3, failures=FailureSchedule.at(0.2, [0]), episode_seconds=1.2)
    penv.reset(seed=0)
    swarm = penv.core.backend.swarm
    start = swarm.positions()[:, 2].copy()
    cause = None
    while penv.agents:
        _, _, terminations, _, infos = penv.step(zeros(penv))
        if terminations.get("drone_0"):
            cause = infos["drone_0"]["termination_cause"]
    z = swarm.positions()[:, 2]
    assert cause == "failure" and not swarm.enabled[0] and swarm.enabled[1:].all()
    assert start[0] - z[0] > 2.0  # about 1 s of (motor-lagged) free fall: ~4 m
    assert swarm.velocities()[0, 2] < -5.0 and swarm.rotor_thrusts()[0].max() < 0.05
    assert np.abs(z[1:] - start[1:]).max() < 0.3

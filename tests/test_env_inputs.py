"""Inputs that used to get through (issue 13, items 5, 6, 7 and 10): each is refused on the call that passes
it, with one ``ValueError`` naming the field or agent (and, for a config, the value and the allowed range),
and leaves the environment exactly as it was; a fuzz test over every ``SwarmEnvConfig`` field checks that
any value either runs (reset + one step) or is refused that way, and that nothing hangs."""

from __future__ import annotations

import math
import signal
import warnings
from contextlib import contextmanager
from dataclasses import fields
from datetime import timedelta

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from herdsim.controllers.comms import CommsParams
from herdsim.controllers.negotiation import MAX_SUBSTEPS, NegotiationParams
from herdsim.controllers.sensing import SensingParams
from herdsim.envs.backends import ACTION_TYPES
from herdsim.envs.benchmark.faults import FailureSchedule, RandomFailures
from herdsim.envs.benchmark.scenarios import SCENARIOS
from herdsim.envs.benchmark.tasks import TASKS, RewardParams, TerminationParams
from herdsim.envs.gym_env import HerdGymEnv
from herdsim.envs.pettingzoo_env import HerdParallelEnv, env, parallel_env
from herdsim.envs.physics.disturbances import VehicleRandomization, WindConfig
from herdsim.envs.physics.quadrotor import FlightConfig, QuadrotorSwarm
from herdsim.envs.swarm_env import BACKENDS, INVALID_ACTIONS, RENDER_MODES, SwarmEnvConfig

N = 4


@contextmanager
def hang_guard(seconds: float, what: str):
    """Turn a hang into a test failure (SIGALRM); generous, so it never fires on a slow machine."""
    def stop(signum, frame):
        raise TimeoutError(f"{what} still running after {seconds} s: it hangs")

    previous = signal.signal(signal.SIGALRM, stop)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def zeros(n: int = N) -> dict:
    return {f"drone_{i}": np.zeros(2, np.float32) for i in range(n)}


# --- item 5: the AEC form rejects a bad action on the turn that passes it -------------------------------
def aec_state(aec) -> tuple:
    """What one AEC call could change: the swarm (global state), whose turn it is, the queued actions."""
    inner = aec.unwrapped
    queued = {a: None if v is None else np.array(v) for a, v in aec.env._actions.items()}
    return (aec.state().copy(), aec.agent_selection, repr(queued), dict(aec._cumulative_rewards),
            [np.array(inner.core.steps)])


AEC_BAD = [
    (np.array([np.nan, 0.0], np.float32), "contains NaN or inf"),
    (np.array([0.0, np.inf]), "contains NaN or inf"),
    (np.zeros(3, np.float32), r"must have shape \(2,\), got \(3,\)"),
    (np.zeros((1, 2)), r"must have shape \(2,\), got \(1, 2\)"),
    (["a", "b"], "must hold real numbers .* <U1"),
    (np.array([True, False]), "must hold real numbers .* dtype bool"),
    ([True, 0.5], "must hold real numbers .* bools"),
    (None, r"is None: a live agent needs a \(2,\) array"),
]


@pytest.mark.parametrize(("action", "message"), AEC_BAD, ids=[m for _, m in AEC_BAD])
@pytest.mark.parametrize("turn", [0, N - 1])
def test_aec_env_rejects_a_bad_action_on_its_own_turn_and_stays_usable(action, message, turn):
    aec = env(n_drones=N)
    aec.reset(seed=0)
    for _ in range(turn):  # earlier agents of the cycle act first
        aec.step(np.zeros(2, np.float32))
    agent = f"drone_{turn}"
    assert aec.agent_selection == agent
    before = aec_state(aec)
    with pytest.raises(ValueError, match=f"action of '{agent}' {message}"):
        aec.step(action)
    assert_same(before, aec_state(aec))
    with pytest.raises(ValueError, match=f"action of '{agent}'"):  # refused again, not queued
        aec.step(action)
    for _ in range(turn, N):  # the valid actions complete the cycle: exactly one step of the swarm
        aec.step(np.zeros(2, np.float32))
    assert aec.agent_selection == "drone_0" and int(np.asarray(aec.unwrapped.core.steps).sum()) == 1
    reference = parallel_env(n_drones=N)
    reference.reset(seed=0)
    reference.step(zeros())
    np.testing.assert_array_equal(aec.state(), reference.state())  # the same step as the parallel env's


def test_aec_env_with_clip_takes_nan_on_its_turn_as_the_parallel_env_does():
    aec, reference = env(n_drones=N, invalid_actions="clip"), parallel_env(n_drones=N, invalid_actions="clip")
    aec.reset(seed=0)
    reference.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        aec.step(np.array([np.nan, 0.0], np.float32))
        for _ in range(N - 1):
            aec.step(np.zeros(2, np.float32))
        reference.step({**zeros(), "drone_0": np.array([np.nan, 0.0], np.float32)})
    np.testing.assert_array_equal(aec.state(), reference.state())


def assert_same(before: tuple, after: tuple) -> None:
    assert len(before) == len(after)
    for a, b in zip(before, after, strict=True):
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        elif isinstance(a, list):
            assert_same(tuple(a), tuple(b))
        else:
            assert a == b


# --- item 6 and 10: every rate, length and count is bounded, and named when refused --------------------
CONFIG_BAD = [
    # (keywords, the field as the message names it, the value, the allowed range)
    ({"control_rate_hz": 1e-9}, "SwarmEnvConfig.control_rate_hz", "1e-09", "[1.0, 1000.0]"),
    ({"control_rate_hz": 0.0}, "SwarmEnvConfig.control_rate_hz", "0.0", "[1.0, 1000.0]"),
    ({"control_rate_hz": 1e6}, "SwarmEnvConfig.control_rate_hz", "1000000.0", "[1.0, 1000.0]"),
    ({"control_rate_hz": True}, "SwarmEnvConfig.control_rate_hz", "True", "[1.0, 1000.0]"),
    ({"episode_seconds": 1e9}, "SwarmEnvConfig.episode_seconds", "1000000000.0", "(0.0, 86400.0]"),
    ({"episode_seconds": 86_400.0, "control_rate_hz": 1000.0}, "SwarmEnvConfig.episode_seconds", "86400.0",
     "the most is 10000000"),
    ({"n_drones": 10**6}, "SwarmEnvConfig.n_drones", "1000000", "[2, 10000]"),
    ({"n_drones": True}, "SwarmEnvConfig.n_drones", "True", "[2, 10000]"),
    ({"n_drones": 10_000, "control_rate_hz": 1.0}, "SwarmEnvConfig.control_rate_hz", "1.0",
     "needs 47620 sub-steps per control step, the most is 10000"),
    ({"backend": "mujoco", "n_drones": 5000}, "SwarmEnvConfig.n_drones", "5000", "[2, 2000]"),
    ({"backend": "mujoco", "control_rate_hz": 30.0}, "SwarmEnvConfig.control_rate_hz", "30.0",
     "integer multiple of physics_dt"),
    ({"render_size": 5}, "SwarmEnvConfig.render_size", "5", "[16, 4096]"),
    ({"render_size": "ab"}, "SwarmEnvConfig.render_size", "'ab'", "[16, 4096]"),
    ({"render_size": (5, 100)}, "SwarmEnvConfig.render_size", "5", "[16, 4096]"),
    ({"render_size": (100, True)}, "SwarmEnvConfig.render_size", "True", "[16, 4096]"),
    ({"sensing_range": 1.0}, "SwarmEnvConfig.sensing_range", "1.0", "[6.0, 1000.0]"),
    ({"sensing_range": 7.0, "task": "aggregate", "scenario": "case2"}, "SwarmEnvConfig.sensing_range", "7.0",
     "[8.4, 1000.0]"),
    ({"scenario": "case4"}, "SwarmEnvConfig.n_drones", "10", "[77, 144]"),
    ({"altitude": 1e9}, "SwarmEnvConfig.altitude", "1000000000.0", "(0.0, 1000.0]"),
    ({"max_acceleration": True}, "SwarmEnvConfig.max_acceleration", "True", "(0.0, 100.0]"),
    ({"scale": 1e9}, "SwarmEnvConfig.scale", "1000000000.0", "[0.001, 1000.0]"),
    ({"n_sectors": 1000}, "SwarmEnvConfig.n_sectors", "1000", "[3, 36]"),
    ({"metrics_every": -1}, "SwarmEnvConfig.metrics_every", "-1", "[0, 10000000]"),
    ({"seed": True}, "SwarmEnvConfig.seed", "True", "integer >= 0"),
    ({"seed": -1}, "SwarmEnvConfig.seed", "-1", "integer >= 0"),
    ({"negotiation": NegotiationParams(substeps=20, init_time=600.0)}, "SwarmEnvConfig.negotiation.init_time",
     "600.0", "600000 negotiation sub-steps"),
    ({"backend": "mujoco", "flight": 3}, "SwarmEnvConfig.flight", "3", "FlightConfig or None"),
    ({"comms": CommsParams(delay=1e6)}, "SwarmEnvConfig.comms.delay", "1000000.0", "the most is 2000000"),
    ({"comms": CommsParams(jitter=1e4, jitter_distribution="exponential")}, "SwarmEnvConfig.comms.jitter",
     "10000.0", "the most is 2000000"),
]


@pytest.mark.parametrize(("kwargs", "name", "value", "allowed"), CONFIG_BAD, ids=[str(c[0]) for c in CONFIG_BAD])
def test_config_refuses_what_would_not_run_naming_field_value_and_range(kwargs, name, value, allowed):
    with hang_guard(60, f"SwarmEnvConfig(**{kwargs})"), pytest.raises(ValueError) as info:
        SwarmEnvConfig(**kwargs)
    message = str(info.value)
    assert f"{name} = {value}" in message or (name in message and value in message), message
    assert allowed in message and "\n" not in message


PARAMS_BAD = [
    (lambda: NegotiationParams(substeps=MAX_SUBSTEPS + 1), "NegotiationParams.substeps = 10001", "[1, 10000]"),
    (lambda: NegotiationParams(substeps=2.0), "NegotiationParams.substeps = 2.0", "[1, 10000]"),
    (lambda: NegotiationParams(substeps=True), "NegotiationParams.substeps = True", "[1, 10000]"),
    (lambda: NegotiationParams(init_time=1e6), "NegotiationParams.init_time = 1000000.0", "[0.0, 600.0]"),
    (lambda: NegotiationParams(c1=True), "NegotiationParams.c1 = True", "(0.0, inf)"),
    (lambda: FlightConfig(physics_dt=1e-9), "FlightConfig.physics_dt = 1e-09", "[0.0001, 0.05]"),
    (lambda: FlightConfig(physics_dt=1e-4, control_dt=1.0), "FlightConfig.control_dt = 1.0", "the most is 1000"),
    (lambda: FlightConfig(n_drones=10**6), "FlightConfig.n_drones = 1000000", "<= 2000"),
    (lambda: FlightConfig(n_drones=True), "FlightConfig.n_drones = True", "<= 2000"),
    (lambda: FlightConfig(floor_contact=1), "FlightConfig.floor_contact = 1", "True or False"),
    (lambda: FlightConfig(k_pz=True), "FlightConfig.k_pz = True", "[0.0, inf)"),
]


@pytest.mark.parametrize(("make", "names", "allowed"), PARAMS_BAD, ids=[p[1] for p in PARAMS_BAD])
def test_negotiation_and_flight_parameters_are_bounded(make, names, allowed):
    with pytest.raises(ValueError) as info:
        make()
    assert names in str(info.value) and allowed in str(info.value)


def test_the_limits_themselves_run():
    """The edges of the ranges are accepted and run (the lowest rate, the most sectors, a long episode)."""
    for kwargs in ({"control_rate_hz": 1.0}, {"control_rate_hz": 1000.0}, {"n_sectors": 36},
                   {"sensing_range": 6.0}, {"scenario": "case4", "n_drones": 77},
                   {"episode_seconds": 86_400.0, "control_rate_hz": 100.0}, {"comms": CommsParams(delay=10.0)}):
        penv = parallel_env(**kwargs)
        with hang_guard(60, f"reset + step of {kwargs}"):
            penv.reset(seed=0)
            penv.step({})


@pytest.mark.parametrize("make", [HerdParallelEnv, HerdGymEnv, parallel_env, lambda **kw: env(**kw)])
def test_env_constructors_refuse_a_config_that_is_no_swarm_env_config(make):
    with pytest.raises(ValueError, match=r"config = 5 is invalid: it must be a SwarmEnvConfig"):
        make(config=5)


def test_sensing_range_too_short_for_the_layout_fails_at_construction_not_reset():
    with pytest.raises(ValueError, match=r"SwarmEnvConfig\.sensing_range = 1\.0 .*scenario 'case1'"):
        parallel_env(sensing_range=1.0)
    parallel_env(sensing_range=6.0).reset(seed=0)  # the cloud's spacing itself is fine


# --- item 10: seeds ------------------------------------------------------------------------------------
BAD_SEEDS = [True, False, -1, 1.5, "1", np.bool_(True)]


@pytest.mark.parametrize("seed", BAD_SEEDS, ids=map(repr, BAD_SEEDS))
def test_reset_refuses_a_seed_that_is_no_natural_number_and_changes_nothing(seed):
    penv, gym, aec = parallel_env(n_drones=N), HerdGymEnv(n_drones=N), env(n_drones=N)
    for e, step in ((penv, lambda: penv.step(zeros())), (gym, lambda: gym.step(np.zeros((N, 2)))),
                    (aec, lambda: [aec.step(np.zeros(2, np.float32)) for _ in range(N)])):
        e.reset(seed=0)
        step()
        before = e.unwrapped.state().copy()
        with pytest.raises(ValueError, match=r"reset\(seed\) = .* is invalid: it must be an integer >= 0"):
            e.reset(seed=seed)
        np.testing.assert_array_equal(before, e.unwrapped.state())
        step()  # the episode goes on


def test_numpy_integer_seeds_are_seeds():
    a, b = parallel_env(n_drones=N), parallel_env(n_drones=N)
    np.testing.assert_array_equal(a.reset(seed=np.int64(3))[0]["drone_0"], b.reset(seed=3)[0]["drone_0"])
    g, h = HerdGymEnv(n_drones=N), HerdGymEnv(n_drones=N)
    np.testing.assert_array_equal(g.reset(seed=np.uint8(3))[0], h.reset(seed=3)[0])


# --- item 10: the Gymnasium env and the parallel env agree at the end of an episode ---------------------
def test_gym_and_parallel_env_both_refuse_to_step_past_the_time_limit():
    gym, penv = HerdGymEnv(n_drones=N, episode_seconds=0.1), parallel_env(n_drones=N, episode_seconds=0.1)
    gym.reset(seed=0)
    penv.reset(seed=0)
    for _ in range(5):
        *_, truncated, info = gym.step(np.zeros((N, 2)))
        *_, truncations, _ = penv.step(zeros())
    assert truncated and all(truncations.values()) and info["truncation_reason"] == "time_limit"
    before = gym.state().copy()
    for step in (lambda: gym.step(np.zeros((N, 2))), lambda: penv.step(zeros())):
        with pytest.raises(RuntimeError, match=r"ended episode.*call reset\(\) first"):
            step()
    np.testing.assert_array_equal(before, gym.state())
    gym.reset(seed=1)
    gym.step(np.zeros((N, 2)))  # a reset starts the next episode


def test_gym_env_refuses_to_step_after_a_termination():
    gym = HerdGymEnv(n_drones=N, termination=TerminationParams(arena_radius=30.0))
    gym.reset(seed=0)
    push = np.tile([4.0, 0.0], (N, 1))
    terminated = False
    for _ in range(2000):
        *_, terminated, truncated, _ = gym.step(push)
        if terminated or truncated:
            break
    assert terminated
    with pytest.raises(RuntimeError, match="call reset"):
        gym.step(push)


GYM_BAD = [
    (np.zeros((N, 2), dtype=bool), "dtype bool"),
    ([[True, 0.0]] * N, "bools"),
    (np.full((N, 2), np.nan), "NaN or inf"),
    (np.zeros((N, 3)), "shape"),
]


@pytest.mark.parametrize(("action", "message"), GYM_BAD, ids=[m for _, m in GYM_BAD])
def test_gym_env_refuses_bool_and_bad_actions_and_keeps_its_state(action, message):
    gym = HerdGymEnv(n_drones=N)
    gym.reset(seed=0)
    gym.step(np.zeros((N, 2)))
    before = gym.state().copy()
    with pytest.raises(ValueError, match=message):
        gym.step(action)
    np.testing.assert_array_equal(before, gym.state())
    gym.step(np.zeros((N, 2)))


# --- item 7: QuadrotorSwarm.reset checks positions and yaw ----------------------------------------------
@pytest.fixture(scope="module")
def swarm():
    return QuadrotorSwarm(FlightConfig(n_drones=N))


def quad_state(s: QuadrotorSwarm) -> tuple:
    d = s.data
    return d.qpos.copy(), d.qvel.copy(), d.time, s.rotor_thrusts().copy(), s.enabled.copy()


GRID = np.array([[0.0, 0.0, 20.0], [3.0, 0.0, 20.0], [0.0, 3.0, 20.0], [3.0, 3.0, 20.0]])


def with_row(value: float, row: int = 2, col: int = 1) -> np.ndarray:
    p = GRID.copy()
    p[row, col] = value
    return p


RESET_BAD = [
    ({"positions": with_row(np.nan)}, r"positions contains NaN or inf \(drones \[2\]\)"),
    ({"positions": with_row(np.inf, row=0, col=2)}, r"positions contains NaN or inf \(drones \[0\]\)"),
    ({"positions": with_row(-np.inf, row=3, col=0)}, r"positions contains NaN or inf \(drones \[3\]\)"),
    ({"positions": GRID, "yaw": np.nan}, "yaw contains NaN or inf"),
    ({"positions": GRID, "yaw": np.array([0.0, np.nan, 0.0, 0.0])}, r"yaw contains NaN or inf \(drones \[1\]\)"),
    ({"positions": GRID, "yaw": np.zeros(3)}, r"yaw must have shape a scalar or \(4,\), got \(3,\)"),
    ({"positions": GRID, "yaw": np.zeros((N, 1))}, r"yaw must have shape a scalar or \(4,\), got \(4, 1\)"),
    ({"positions": GRID, "yaw": True}, "yaw must hold real numbers .* bool"),
    ({"positions": GRID[:3]}, r"positions must have shape \(4, 3\), got \(3, 3\)"),
    ({"positions": GRID.astype(bool)}, "positions must hold real numbers .* bool"),
]


@pytest.mark.parametrize(("kwargs", "message"), RESET_BAD, ids=[m for _, m in RESET_BAD])
def test_quadrotor_reset_refuses_non_finite_or_misshaped_input_and_changes_nothing(swarm, kwargs, message):
    swarm.reset(GRID + 1.0)
    swarm.step_acceleration(np.zeros((N, 2)), 21.0)
    before = quad_state(swarm)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no MuJoCo warning either
        with pytest.raises(ValueError, match=message):
            swarm.reset(**kwargs)
    after = quad_state(swarm)
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a, b)
    swarm.reset(GRID)  # and a good reset still works
    np.testing.assert_allclose(swarm.positions(), GRID)


# --- the fuzz test over SwarmEnvConfig -------------------------------------------------------------------
JUNK = st.one_of(
    st.none(), st.booleans(), st.integers(-10**30, 10**30), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=4), st.binary(max_size=3), st.lists(st.integers(-3, 3), max_size=3),
    st.tuples(st.integers(-5, 5000), st.integers(-5, 5000)), st.complex_numbers(max_magnitude=10),
    st.sampled_from([np.float64("nan"), np.int64(7), np.bool_(True), np.array([1.0, 2.0]), object(), {"a": 1},
                     np.float32(50.0), 10**400]),
)
"""Values of every type, for any field."""

EDGES = st.sampled_from([-1, 0, 0.0, 1e-9, 0.5, 1e5, 2**63])
"""Numbers just outside (or at) the usual ranges, for any numeric field."""

PLAUSIBLE = {
    "backend": st.sampled_from(BACKENDS),
    # drone counts kept small where they are valid (each valid example runs a reset and a step); the bounds
    # themselves are tested above
    "n_drones": st.one_of(st.integers(2, 40), st.sampled_from([1, 10_001, 2**63])),
    "task": st.sampled_from(sorted(TASKS)),
    "scenario": st.sampled_from([None, *SCENARIOS]),
    "action_type": st.sampled_from(ACTION_TYPES),
    "control_rate_hz": st.one_of(st.floats(1.0, 1000.0), st.sampled_from([25.0, 50.0, 1000.5])),
    "episode_seconds": st.one_of(st.none(), st.floats(1e-4, 86_400.0), st.sampled_from([1e9])),
    "seed": st.one_of(st.none(), st.integers(0, 2**70)),
    "render_mode": st.sampled_from(RENDER_MODES),
    "render_size": st.one_of(st.tuples(st.integers(16, 4096), st.integers(16, 4096)),
                             st.tuples(st.integers(-10, 5000), st.integers(-10, 5000)),
                             st.lists(st.integers(0, 100), max_size=3)),
    "max_acceleration": st.floats(1e-3, 100.0),
    "altitude": st.floats(1e-3, 1000.0),
    "sensing_range": st.floats(1.0, 1000.0),
    "n_sectors": st.integers(3, 36),
    "scale": st.floats(1e-3, 1e3),
    "negotiation": st.one_of(st.none(), st.builds(NegotiationParams, substeps=st.integers(1, 50),
                                                  init_time=st.floats(0.0, 5.0))),
    "rewards": st.just(RewardParams()),
    "termination": st.builds(TerminationParams, collision_distance=st.floats(0.1, 20.0)),
    "metrics_every": st.integers(0, 10**8),
    "flight": st.sampled_from([None, FlightConfig()]),
    "comms": st.sampled_from([None, CommsParams(loss=0.3), CommsParams(delay=0.05, jitter=0.02),
                              CommsParams(delay=1e6)]),
    "sensing": st.sampled_from([None, SensingParams(position_noise=0.1)]),
    "failures": st.sampled_from([None, FailureSchedule.at(0.01, [1]), RandomFailures(0.2, time=0.0),
                                 FailureSchedule.at(1.0, [50])]),
    "wind": st.sampled_from([None, WindConfig(mean=(1.0, 0.0, 0.0))]),
    "vehicles": st.sampled_from([None, VehicleRandomization()]),
    "invalid_actions": st.sampled_from(INVALID_ACTIONS),
    "positions": st.sampled_from([None, 3.0 * np.column_stack([np.arange(10) % 5, np.arange(10) // 5]),
                                  [[0.0, 0.0, 1.0], [4.0, 0.0, 1.0]], np.zeros((2, 2)), [[0.0, np.nan], [4.0, 0.0]]]),
    "task_params": st.sampled_from([None, TASKS["mission"](aggregate_seconds=1.0), TASKS["track"](speed=1.0)]),
    "informed": st.sampled_from([None, np.arange(10) < 2, np.zeros(10, dtype=bool), [True, False]]),
    "clip_actions": st.booleans(),
    "clock": st.sampled_from(["steps", "sum", "wall", None]),
}
"""Values of each field's own type, mostly valid."""
assert set(PLAUSIBLE) == {f.name for f in fields(SwarmEnvConfig)}, "a new SwarmEnvConfig field needs a strategy"

OVERRIDES = st.dictionaries(st.sampled_from(sorted(PLAUSIBLE)), st.none(), min_size=1, max_size=3).flatmap(
    lambda keys: st.fixed_dictionaries({k: st.one_of(PLAUSIBLE[k], PLAUSIBLE[k], EDGES, JUNK) for k in keys}))


@pytest.fixture(scope="module")
def compiled():
    """Both backends stepped once, so that one-time compilation (numba kernels, the scene cache) is not
    charged to the first fuzz example's deadline."""
    for backend in BACKENDS:
        penv = parallel_env(backend=backend, n_drones=2)
        penv.reset(seed=0)
        penv.step({})
        penv.close()


@settings(max_examples=200, deadline=timedelta(seconds=20), derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(overrides=OVERRIDES)
def test_fuzz_every_config_runs_or_is_refused_naming_the_field(compiled, overrides):
    """Random values of random types for one to three fields: either a ``ValueError`` that names one of
    them (on one line), or an env that resets and steps; never another exception, never a hang (the
    deadline: 20 s per example, and a hard stop after 120 s)."""
    with hang_guard(120, f"SwarmEnvConfig(**{overrides!r})"):
        try:
            config = SwarmEnvConfig(**overrides)
        except ValueError as err:
            message = str(err)
            assert any(name in message for name in overrides), (overrides, message)
            assert "\n" not in message
            return
        penv = HerdParallelEnv(config)
        obs, _ = penv.reset(seed=0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # e.g. the clip warning
            penv.step({a: penv.action_space(a).sample() for a in penv.agents})
        assert len(obs) == config.n_drones and all(math.isfinite(x) for x in penv.state())
        penv.close()


# --- the bench checks every cell's config before running any ---------------------------------------------
@pytest.mark.parametrize(("grid", "message"), [
    ({"scenarios": ("case4",), "sizes": (10,)}, r"cells aggregate\|case4\|n=10\|pointmass cannot run \(backends = "
     r"'pointmass', tasks = 'aggregate', scenarios = 'case4', sizes = 10\): SwarmEnvConfig\.n_drones = 10"),
    ({"options": {"episode_seconds": 1e9}}, r"SwarmEnvConfig\.episode_seconds = 1000000000\.0"),
    ({"delays": (1e6,)}, r"sizes = 20, delays = 1e\+06\): SwarmEnvConfig\.comms\.delay = 1000000\.0"),
])
def test_bench_grid_refuses_cells_the_env_config_refuses_before_running(grid, message, tmp_path):
    from herdsim.scripts.bench.execution import run_grid
    from herdsim.scripts.bench.grid import EpisodeOptions, Grid

    options = EpisodeOptions(**grid.pop("options", {}))
    with pytest.raises(ValueError, match=message):
        run_grid(Grid(policies=("idle",), seeds=(0,), options=options, **grid), tmp_path / "out", workers=1,
                 progress=False)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("argv", "message"), [
    (["perf", "env", "--control-rate", "0.5", "--sizes", "4", "--backends", "pointmass", "--vector"],
     "SwarmEnvConfig.control_rate_hz = 0.5 is invalid"),
    (["train", "--episode-seconds", "1e9", "--sizes", "4", "--agents", "8"],
     "SwarmEnvConfig.episode_seconds = 1000000000.0 is invalid"),
])
def test_commands_that_build_envs_refuse_what_the_env_config_refuses_in_one_line(argv, message, capsys, tmp_path):
    from herdsim.scripts.cli import main

    out = ["--out", str(tmp_path / "out")] if argv[0] == "train" else []
    try:
        code = main(argv + out)
    except SystemExit as stop:
        code = stop.code
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert code == 2 and len(err) == 1 and message in err[0], err
    assert not (tmp_path / "out").exists()

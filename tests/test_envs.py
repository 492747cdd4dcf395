"""Contract tests of the PettingZoo / Gymnasium swarm environments over every registered task.

The official checkers (pettingzoo.test.parallel_api_test, parallel_seed_test, api_test on the AEC form,
gymnasium's check_env) run for both backends and every task; the rest checks what the checkers do not:
dtypes and bounds, aliasing, seeding, reward bookkeeping, and agent removal.
"""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

import herdsim.controllers
import herdsim.envs
from herdsim.envs.benchmark.metrics import SNAPSHOT_KEYS
from herdsim.envs.benchmark.tasks import REWARD_TERMS, TASKS, TerminationParams
from herdsim.envs.gym_env import ENV_IDS, HerdGymEnv, register_envs
from herdsim.envs.pettingzoo_env import HerdParallelEnv, env, parallel_env
from herdsim.envs.swarm_env import SwarmEnvConfig

SOURCE_DIRS = tuple(Path(m.__file__).resolve().parent for m in (herdsim.envs, herdsim.controllers))
"""Where herdsim's own code lives (not any path that happens to contain 'herdsim', such as a checkout's .venv)."""

BACKENDS = ["pointmass", "mujoco"]  # no skip: a missing or renamed MuJoCo backend must fail here
# small, short episodes: the checkers then also cover truncation and the reset after it
SMALL = {"pointmass": {"n_drones": 8, "episode_seconds": 3.0},
         "mujoco": {"n_drones": 4, "episode_seconds": 0.6}}


def small(backend: str, task: str, **extra: object) -> dict:
    return {"backend": backend, "task": task, **SMALL[backend], **extra}


def rollout(penv: HerdParallelEnv, seed: int, steps: int, action: float = 0.0) -> list[dict]:
    """Observations of ``steps`` steps under a constant action (x component ``action``)."""
    obs, _ = penv.reset(seed=seed)
    frames = [obs]
    for _ in range(steps):
        act = {a: np.array([action, 0.0], np.float32) for a in penv.agents}
        obs, *_ = penv.step(act)
        frames.append(obs)
    return frames


def test_default_call_works_as_written():
    penv = parallel_env(backend="pointmass", n_drones=10, task="aggregate")
    obs, infos = penv.reset(seed=0)
    assert penv.agents == [f"drone_{i}" for i in range(10)]
    assert obs["drone_3"].shape == (41,) and obs["drone_3"].dtype == np.float32
    assert set(infos) == set(penv.agents)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"backend": "bullet"}, "backend"),
        ({"n_drones": 1}, "n_drones"),
        ({"n_drones": 2.5}, "n_drones"),
        ({"task": "hover"}, "task"),
        ({"scenario": "case9"}, "scenario"),
        ({"action_type": "torque"}, "action_type"),
        ({"action_type": "rotor_thrust"}, "action_type"),  # MuJoCo only
        ({"control_rate_hz": 0.0}, "control_rate_hz"),
        ({"episode_seconds": -1.0}, "episode_seconds"),
        ({"seed": -3}, "seed"),
        ({"render_mode": "human"}, "render_mode"),
        ({"max_acceleration": 0.0}, "max_acceleration"),
        ({"sensing_range": float("nan")}, "sensing_range"),
        ({"n_drone": 10}, "n_drone"),  # misspelt option
    ],
)
def test_invalid_config_raises_value_error_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        parallel_env(**kwargs)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("task", list(TASKS))
def test_pettingzoo_checkers(backend, task):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checkers warn about infinite bounds etc. in other envs only
        parallel_api_test(parallel_env(**small(backend, task)), num_cycles=400)
        parallel_seed_test(lambda: parallel_env(**small(backend, task)), num_cycles=60)
        api_test(env(**small(backend, task)), num_cycles=60)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("task", list(TASKS))
def test_gymnasium_check_env(backend, task):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(HerdGymEnv(**small(backend, task, render_mode="rgb_array")))
    ours = [w for w in caught if any(Path(w.filename).resolve().is_relative_to(d) for d in SOURCE_DIRS)]
    assert not ours and not [w for w in caught if "obs" in str(w.message).lower()]


def test_registered_ids_are_idempotent_and_make_the_task():
    register_envs()
    register_envs()
    for task, env_id in ENV_IDS.items():
        made = gymnasium.make(env_id, n_drones=6)
        assert made.unwrapped.config.task == task
        assert made.unwrapped.config.backend == "pointmass"
        obs, _ = made.reset(seed=1)
        assert obs.shape == (6, 41)
        made.close()


@pytest.mark.parametrize("task", list(TASKS))
def test_observations_float32_in_space_finite_and_fresh(task):
    penv = parallel_env(backend="pointmass", n_drones=12, task=task)
    obs, _ = penv.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(30):
        actions = {a: rng.uniform(-2, 2, 2).astype(np.float32) for a in penv.agents}
        new, *_ = penv.step(actions)
        for agent, o in new.items():
            assert o.dtype == np.float32 and o.shape == (41,)
            assert np.isfinite(o).all()
            assert penv.observation_space(agent).contains(o)
            assert not np.may_share_memory(o, obs[agent])
        obs = new
    assert penv.state_space.contains(penv.state())


def test_no_constant_observation_entries_except_documented():
    """Over a scripted episode every entry varies, except vz and the altitude error on point masses."""
    from herdsim.controllers.policies import ShepherdingPolicy

    penv = parallel_env(backend="pointmass", n_drones=30, task="track", scenario="case2")
    policy = ShepherdingPolicy()
    obs, _ = penv.reset(seed=0)
    rows = []
    for _ in range(150):
        stacked = np.stack([obs[a] for a in penv.agents])
        rows.append(stacked)
        actions = policy(stacked)
        obs, *_ = penv.step(dict(zip(penv.agents, actions, strict=True)))
    spread = np.ptp(np.concatenate(rows), axis=0)
    layout = penv.core.layout
    constant = {int(k) for k in np.flatnonzero(spread == 0)}
    expected = {layout.slices["velocity"].start + 2, layout.slices["altitude_error"].start}
    assert constant == expected


def test_same_seed_same_episode_different_seed_differs():
    penv = parallel_env(backend="pointmass", n_drones=10, task="track")
    a = rollout(penv, 7, 20, 1.0)
    b = rollout(penv, 7, 20, 1.0)
    c = rollout(penv, 8, 20, 1.0)
    for fa, fb in zip(a, b, strict=True):
        assert all(np.array_equal(fa[k], fb[k]) for k in fa)
    assert not np.array_equal(a[0]["drone_0"], c[0]["drone_0"])
    # consecutive unseeded resets draw new episodes
    first, _ = penv.reset()
    second, _ = penv.reset()
    assert not np.array_equal(first["drone_0"], second["drone_0"])


def test_config_seed_fixes_the_first_unseeded_reset():
    a, _ = parallel_env(n_drones=10, seed=5).reset()
    b, _ = parallel_env(n_drones=10, seed=5).reset()
    assert np.array_equal(a["drone_4"], b["drone_4"])


@pytest.mark.parametrize("task", list(TASKS))
def test_reward_terms_sum_to_reward(task):
    penv = parallel_env(backend="pointmass", n_drones=10, task=task)
    penv.reset(seed=2)
    rng = np.random.default_rng(1)
    seen_nonzero = set()
    for _ in range(40):
        actions = {a: rng.uniform(-5, 5, 2).astype(np.float32) for a in penv.agents}
        _, rewards, _, _, infos = penv.step(actions)
        for agent, reward in rewards.items():
            terms = infos[agent]["reward_terms"]
            assert list(terms) == list(REWARD_TERMS)
            assert reward == pytest.approx(sum(terms.values()), abs=1e-12)
            assert all(v <= 0.0 for k, v in terms.items() if k != "alive")  # penalties
            assert terms["alive"] == (0.0 if terms["termination"] < 0.0 else 1.0)  # the bonus, not when leaving
            seen_nonzero |= {k for k, v in terms.items() if v != 0.0}
    assert {"uniformity", "alignment", "effort"} <= seen_nonzero
    gym_env = HerdGymEnv(n_drones=10, task=task)
    gym_env.reset(seed=0)
    _, reward, *_, info = gym_env.step(gym_env.action_space.sample())
    assert reward == pytest.approx(sum(info["reward_terms"].values()), abs=1e-9)


def test_terminated_drone_is_removed_frozen_and_never_returns():
    """Drone 0 accelerates out of a small arena; it terminates, leaves ``agents`` and every graph."""
    penv = parallel_env(n_drones=10, termination=TerminationParams(arena_radius=25.0), episode_seconds=20.0)
    penv.reset(seed=0)
    gone_at = None
    for step in range(400):
        actions = {a: np.zeros(2, np.float32) for a in penv.agents}
        if "drone_0" in actions:
            actions["drone_0"] = np.array([5.0, 0.0], np.float32)
        _, rewards, terminations, _, infos = penv.step(actions)
        if gone_at is None and terminations.get("drone_0"):
            gone_at = step
            assert infos["drone_0"]["termination_cause"] == "out_of_arena"
            assert infos["drone_0"]["reward_terms"]["termination"] == -penv.config.rewards.termination
            frozen = penv.core.backend.positions()[0].copy()
        elif gone_at is not None:
            assert "drone_0" not in penv.agents
            assert "drone_0" not in rewards and "drone_0" not in terminations and "drone_0" not in infos
            ctx = penv.core.context
            assert not np.isin(0, ctx.graph.i) and not np.isin(0, ctx.graph.j)
            assert np.array_equal(penv.core.backend.positions()[0], frozen)
        if not penv.agents:
            break
    assert gone_at is not None and gone_at > 10
    assert len(penv.possible_agents) == 10 and "drone_0" not in penv.agents


def test_collision_terminates_both_drones():
    penv = parallel_env(n_drones=10, termination=TerminationParams(collision_distance=1.0))
    obs, _ = penv.reset(seed=4)
    layout = penv.core.layout
    # fly every drone towards its nearest line-of-sight neighbour until two of them meet
    for _ in range(300):
        actions = {}
        for a in penv.agents:
            rel = layout.get(obs[a], "sector_rel_pos")
            present = layout.get(obs[a], "sector_present") > 0
            nearest = rel[present][np.argmin(np.linalg.norm(rel[present], axis=1))]
            actions[a] = (3.0 * nearest / np.linalg.norm(nearest)).astype(np.float32)
        obs, _, terminations, _, infos = penv.step(actions)
        collided = [a for a, t in terminations.items() if t]
        if collided:
            assert len(collided) >= 2
            assert all(infos[a]["termination_cause"] == "collision" for a in collided)
            assert not set(collided) & set(penv.agents)
            return
    pytest.fail("no collision happened")


def test_metrics_in_infos_on_the_last_step():
    penv = parallel_env(n_drones=10, episode_seconds=1.0)
    penv.reset(seed=0)
    while penv.agents:
        _, _, _, truncations, infos = penv.step({a: np.zeros(2, np.float32) for a in penv.agents})
    assert all(truncations.values())
    metrics = infos["drone_0"]["metrics"]
    assert {"m1", "m2", "components", "min_distance"} <= set(metrics) <= {*SNAPSHOT_KEYS, "alive"}
    assert metrics["alive"] == 10.0 and metrics["components"] == 1.0
    every = parallel_env(n_drones=10, metrics_every=5)
    every.reset(seed=0)
    got = [bool(every.step({a: np.zeros(2, np.float32) for a in every.agents})[4]["drone_0"].get("metrics"))
           for _ in range(10)]
    assert got == [False, False, False, False, True] * 2


def test_render_rgb_array_draws_the_swarm():
    penv = parallel_env(n_drones=10, render_mode="rgb_array", render_size=(200, 150))
    penv.reset(seed=0)
    frame = penv.render()
    assert frame.shape == (150, 200, 3) and frame.dtype == np.uint8
    drone_pixels = np.all(frame == (40, 90, 200), axis=-1) | np.all(frame == (235, 130, 20), axis=-1)
    assert drone_pixels.sum() >= 10 * 12  # ten discs of at least radius 2 px
    assert parallel_env(n_drones=10).render() is None


@pytest.mark.parametrize("backend", BACKENDS)
def test_supersuit_vector_env_steps_and_resets(backend):
    ss = pytest.importorskip("supersuit")
    base_class = "stable_baselines3" if importlib.util.find_spec("stable_baselines3") else "gymnasium"
    penv = parallel_env(backend=backend, n_drones=6, episode_seconds=0.5, seed=0)
    vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(penv), 2, num_cpus=0, base_class=base_class)
    obs = vec.reset()  # seeded by the config: SuperSuit's SB3 wrapper cannot pass reset(seed=) on
    obs = obs[0] if isinstance(obs, tuple) else obs
    assert obs.shape == (12, 41)
    dones = 0
    for _ in range(60):  # 25 steps per episode: two and a bit episodes, auto-reset in between
        out = vec.step(np.zeros((12, 2), np.float32))
        obs, rewards = out[0], out[1]
        dones += int(np.asarray(out[3] if len(out) == 5 else out[2]).any())
        assert obs.shape == (12, 41) and np.isfinite(rewards).all()
    assert dones == 2
    vec.close()


def test_config_object_and_overrides():
    config = SwarmEnvConfig(n_drones=7, task="track")
    penv = HerdParallelEnv(config, control_rate_hz=25.0)
    assert penv.config.n_drones == 7 and penv.config.control_rate_hz == 25.0
    assert penv.core.max_steps == 60 * 25  # the track task's default 60 s


# --- MuJoCo backend ------------------------------------------------------------------------------------
def test_mujoco_rotor_thrust_crash_removes_the_drone_for_good():
    """drone_0's rotors stop: it falls 20 m, crashes, leaves ``agents``; hovering drones stay."""
    penv = parallel_env(backend="mujoco", n_drones=4, action_type="rotor_thrust", episode_seconds=10.0)
    penv.reset(seed=0)
    hover = penv.core.backend.swarm.hover_rotor_thrust
    crash_step = None
    for step in range(200):
        actions = {a: np.full(4, hover, np.float32) for a in penv.agents}
        if "drone_0" in actions:
            actions["drone_0"] = np.zeros(4, np.float32)
        _, _, terminations, _, infos = penv.step(actions)
        if terminations.get("drone_0"):
            crash_step = step
            assert infos["drone_0"]["termination_cause"] == "crash"
        if crash_step is not None and step > crash_step:
            assert "drone_0" not in penv.agents and "drone_0" not in terminations
        if not penv.agents:
            break
    assert crash_step is not None and 80 < crash_step < 130  # a 20 m free fall takes 2.0 s = 100 steps
    assert penv.agents == ["drone_1", "drone_2", "drone_3"]
    assert np.abs(penv.core.backend.positions()[1:, 2] - 20.0).max() < 0.5


def test_mujoco_acceleration_action_flies_through_the_converter():
    """A constant +x command of 1 m/s² for 2 s gives vx ≈ 2 m/s at constant altitude."""
    penv = parallel_env(backend="mujoco", n_drones=4, termination=TerminationParams(collision_distance=0.0))
    penv.reset(seed=1)
    for _ in range(100):
        penv.step({a: np.array([1.0, 0.0], np.float32) for a in penv.agents})
    v = penv.core.backend.velocities()
    assert np.all(np.abs(v[:, 0] - 2.0) < 0.25) and np.all(np.abs(v[:, 1]) < 0.05)
    assert np.abs(penv.core.backend.positions()[:, 2] - 20.0).max() < 0.3


def test_mujoco_attitude_action_level_hover_holds_altitude():
    penv = parallel_env(backend="mujoco", n_drones=4, action_type="attitude")
    penv.reset(seed=2)
    weight = penv.core.backend.swarm.mass * 9.81
    low, high = penv.action_space("drone_0").low, penv.action_space("drone_0").high
    assert low[3] == 0.0 and high[3] > 2 * weight and high[0] == pytest.approx(np.radians(30.0))
    for _ in range(50):
        obs, *_ = penv.step({a: np.array([0.0, 0.0, 0.0, weight], np.float32) for a in penv.agents})
    layout = penv.core.layout
    assert all(abs(layout.get(o, "altitude_error")[0]) < 0.05 for o in obs.values())


def test_mujoco_mission_takes_off_and_climbs():
    penv = parallel_env(backend="mujoco", n_drones=6, task="mission")
    obs, _ = penv.reset(seed=0)
    ground = penv.core.backend.ground
    assert np.allclose(penv.core.backend.positions()[:, 2], ground)
    from herdsim.controllers.policies import ShepherdingPolicy

    policy = ShepherdingPolicy()
    for _ in range(450):  # 9 s: the climb to 20 m at 3 m/s takes 6.6 s
        actions = policy(np.stack([obs[a] for a in penv.agents]))
        obs, *_ = penv.step(dict(zip(penv.agents, actions, strict=True)))
    assert len(penv.agents) == 6
    assert np.abs(penv.core.backend.positions()[:, 2] - 20.0).max() < 0.5


def test_same_observation_layout_on_both_backends():
    point, quad = parallel_env(n_drones=5), parallel_env(backend="mujoco", n_drones=5)
    assert point.observation_space("drone_0") == quad.observation_space("drone_0")
    assert point.action_space("drone_0") == quad.action_space("drone_0")
    assert point.state_space == quad.state_space

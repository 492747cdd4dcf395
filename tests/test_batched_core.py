"""The batched core and the native vector env: B worlds stepped together are B independent episodes.

What must hold (issue "One batched swarm core"): a batch of worlds equals the same worlds stepped one at
a time, per world, bit for bit on point masses; no edge ever joins two worlds; worlds reset on their own;
the vector env follows Gymnasium's vector conventions (spaces, seeding as ``reset(seed=s + i)``,
same-step autoreset with ``final_obs``) and equals B single envs through terminations and time limits.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import herdsim.envs  # noqa: F401  (registers the ids)
from herdsim.controllers.graph import metric_graph, world_metric_graph
from herdsim.envs.benchmark.faults import RandomFailures
from herdsim.envs.core import SingleWorldCore, SwarmCore
from herdsim.envs.gym_env import ENV_IDS, HerdGymEnv
from herdsim.envs.swarm_env import SwarmEnvConfig
from herdsim.envs.vector_env import HerdVectorEnv


def random_actions(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return rng.uniform(-4.0, 4.0, shape)


def run_batch(config: SwarmEnvConfig, seeds: list[int], steps: int) -> list:
    """Observations, rewards and alive flags of ``steps`` steps of one core over ``len(seeds)`` worlds
    (world w: episode drawn from seed ``seeds[w]``, actions from generator ``100 + seeds[w]``)."""
    core = SwarmCore(config, n_worlds=len(seeds))
    obs, _ = core.reset([np.random.default_rng(s) for s in seeds])
    actors = [np.random.default_rng(100 + s) for s in seeds]
    frames = [(obs, None, core.alive.copy())]
    for _ in range(steps):
        actions = np.stack([random_actions(r, (config.n_drones, 2)) for r in actors])
        result = core.step(actions)
        frames.append((result.obs, result.reward, core.alive.copy()))
        if result.ended.any():
            break
    return frames


@pytest.mark.parametrize("task", ["aggregate", "track", "mission"])
def test_batch_equals_worlds_one_at_a_time(task):
    """Random actions make drones collide and leave: the batch must still equal each world alone."""
    config = SwarmEnvConfig(n_drones=9, task=task, episode_seconds=3.0, failures=RandomFailures(0.25, 1.0))
    seeds = [0, 1, 2, 3, 4]
    batch = run_batch(config, seeds, 150)
    lost = 0
    for w, seed in enumerate(seeds):
        alone = run_batch(config, [seed], 150)
        assert len(alone) == len(batch)
        for (obs_b, rew_b, alive_b), (obs_1, rew_1, alive_1) in zip(batch, alone, strict=True):
            np.testing.assert_array_equal(obs_b[w], obs_1[0])
            np.testing.assert_array_equal(alive_b[w], alive_1[0])
            if rew_b is not None:
                np.testing.assert_array_equal(rew_b[w], rew_1[0])
        lost += int((~batch[-1][2][w]).sum())
    assert lost >= 5, "the episodes must be hard enough that drones leave"


def run_core(core: SwarmCore, seeds: list[int], steps: int, fused: bool) -> list[tuple]:
    """Every array a step gives (observations, rewards, causes, estimates, roles, graphs) over ``steps`` steps of
    random actions, resetting ended worlds from new seeds, with the step fused or one kernel call per stage."""
    core.fused_step = fused
    obs, _ = core.reset([np.random.default_rng(s) for s in seeds])
    actor, frames = np.random.default_rng(seeds[0] + 7), [(obs,)]
    for t in range(steps):
        result = core.step(random_actions(actor, (len(seeds), core.n, core.act_dim)))
        c, los, graph = core.negotiator.centre, core.los, core.context.graph
        frames.append((result.obs, result.reward, result.acted, *result.causes.values(), c.p_hat, c.v_hat, c.a_hat,
                       core.herding.copy(), los.i, los.j, los.offset, los.distance, los.sector, graph.i, graph.j,
                       graph.offset, graph.distance))
        ended = np.flatnonzero(result.ended)
        if ended.size:
            frames.append(core.reset_worlds(ended, [np.random.default_rng(10_000 + t * len(seeds) + w)
                                                    for w in ended])[:1])
    return frames


@settings(max_examples=30, deadline=None)
@given(worlds=st.integers(1, 4), n=st.one_of(st.integers(2, 64), st.just(300)), seed=st.integers(0, 2**31 - 1),
       task=st.sampled_from(["aggregate", "track", "mission"]), failures=st.booleans(),
       collision=st.sampled_from([0.5, 3.0]))
def test_the_fused_control_step_equals_the_kernels_called_one_by_one(worlds, n, seed, task, failures, collision):
    """The one compiled call of a control step gives the very numbers of the composed kernels: random actions
    (drones collide and leave, worlds reset), failures, tracking with informed drones, the mission's phases."""
    from herdsim.envs.benchmark.tasks import TerminationParams

    config = SwarmEnvConfig(n_drones=n, task=task, episode_seconds=0.6, termination=TerminationParams(collision),
                            failures=RandomFailures(0.25, 0.3) if failures else None)
    seeds = [seed + w for w in range(worlds)]
    core = SwarmCore(config, n_worlds=worlds)
    fused, composed = run_core(core, seeds, 45, True), run_core(core, seeds, 45, False)
    for step, (a, b) in enumerate(zip(fused, composed, strict=True)):
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            np.testing.assert_array_equal(x, y, err_msg=f"step {step}, field {k}")


def test_the_fused_control_step_is_exercised_by_terminations_and_resets():
    """The property above is not vacuous: at these settings drones do collide, fail and leave, and worlds reset."""
    from herdsim.envs.benchmark.tasks import TerminationParams

    config = SwarmEnvConfig(n_drones=20, episode_seconds=0.6, termination=TerminationParams(3.0),
                            failures=RandomFailures(0.25, 0.3))
    frames = run_core(SwarmCore(config, n_worlds=3), [0, 1, 2], 45, True)
    steps = [f for f in frames if len(f) > 1]  # (obs, reward, acted, crash, collision, out, failure, …)
    collided, failed = sum(int(f[4].sum()) for f in steps), sum(int(f[6].sum()) for f in steps)
    assert len(frames) - len(steps) >= 2, "worlds must reset inside the run"
    assert collided >= 5 and failed >= 5


@settings(max_examples=25, deadline=None)
@given(worlds=st.integers(1, 5), n=st.integers(2, 80), seed=st.integers(0, 2**31 - 1),
       spread=st.floats(2.0, 40.0))
def test_world_graph_is_block_diagonal_and_equals_each_world_alone(worlds, n, seed, spread):
    """All worlds share one coordinate frame (they overlap in space), yet no edge joins two of them."""
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-spread, spread, (worlds, n, 2))
    alive = rng.random((worlds, n)) > 0.2
    graph = world_metric_graph(positions, alive, 8.4)
    assert graph.n == worlds * n
    np.testing.assert_array_equal(graph.i // n, graph.j // n)  # never across worlds
    assert np.all(np.diff(graph.i) >= 0)
    for w in range(worlds):
        live = np.flatnonzero(alive[w])
        in_world = graph.i // n == w
        if live.size < 2:
            assert not in_world.any()
            continue
        alone = metric_graph(positions[w, live], 8.4)
        np.testing.assert_array_equal(graph.i[in_world] - w * n, live[alone.i])
        np.testing.assert_array_equal(graph.j[in_world] - w * n, live[alone.j])
        np.testing.assert_array_equal(graph.offset[in_world], alone.offset)


def test_reset_of_some_worlds_leaves_the_others_untouched():
    config = SwarmEnvConfig(n_drones=8, episode_seconds=10.0)
    core = SwarmCore(config, n_worlds=3)
    twin = SwarmCore(config, n_worlds=3)
    for c in (core, twin):
        c.reset([np.random.default_rng(s) for s in (0, 1, 2)])
    actions = random_actions(np.random.default_rng(9), (3, 8, 2))
    for _ in range(20):
        core.step(actions)
        twin.step(actions)
    obs, _ = core.reset_worlds(np.array([1]), [np.random.default_rng(7)])
    fresh, _ = SwarmCore(config, n_worlds=1).reset([np.random.default_rng(7)])
    np.testing.assert_array_equal(obs[0], fresh[0])
    assert core.steps.tolist() == [20, 0, 20] and core.time[1] == 0.0
    for _ in range(10):  # worlds 0 and 2 go on exactly as in the twin that was not reset
        a, b = core.step(actions), twin.step(actions)
        for w in (0, 2):
            np.testing.assert_array_equal(a.obs[w], b.obs[w])
            np.testing.assert_array_equal(a.reward[w], b.reward[w])


@pytest.mark.parametrize("task", ["track", "mission"])
def test_reward_terms_read_late_equal_those_read_at_once(task):
    """A step's reward terms (scored on first read, from the step's context) do not depend on when they are read:
    after later steps and a reset of one world (which rewinds its clock), the moving target is still the one at
    the step's own end time."""
    def run(read_at_once: bool) -> list[np.ndarray]:
        core = SwarmCore(SwarmEnvConfig(n_drones=10, task=task), n_worlds=2)
        core.reset([np.random.default_rng(s) for s in (1, 2)])
        actions, results = random_actions(np.random.default_rng(3), (2, 10, 2)), []
        for k in range(30):
            result = core.step(actions)
            results.append(result.terms.copy() if read_at_once else result)
            if k == 20:
                core.reset_worlds(np.array([0]), [np.random.default_rng(7)])
        return [r if read_at_once else r.terms for r in results]

    for early, late in zip(run(True), run(False), strict=True):
        np.testing.assert_array_equal(early, late)


def test_single_world_core_is_the_batched_core_with_one_world():
    config = SwarmEnvConfig(n_drones=10, task="track")
    single, batch = SingleWorldCore(config), SwarmCore(config)
    obs_s, _ = single.reset(np.random.default_rng(3))
    obs_b, _ = batch.reset([np.random.default_rng(3)])
    np.testing.assert_array_equal(obs_s, obs_b[0])
    actions = random_actions(np.random.default_rng(0), (10, 2))
    one, many = single.step(actions), batch.step(actions[None])
    np.testing.assert_array_equal(one.obs, many.obs[0])
    np.testing.assert_array_equal(one.terms, many.terms[:, 0])
    assert single.state().shape == (single.state_size,)
    np.testing.assert_array_equal(single.state(), batch.state()[0])


def test_core_refuses_bad_world_counts_and_batched_comms():
    from herdsim.controllers.comms import CommsParams

    for bad in (0, -1, 1.5, True, 10**6):
        with pytest.raises(ValueError, match="n_worlds"):
            SwarmCore(SwarmEnvConfig(), n_worlds=bad)
    with pytest.raises(ValueError, match="n_worlds=1"):
        SwarmCore(SwarmEnvConfig(comms=CommsParams(loss=0.1)), n_worlds=2)
    core = SwarmCore(SwarmEnvConfig(n_drones=4), n_worlds=2)
    core.reset([np.random.default_rng(0), np.random.default_rng(1)])
    with pytest.raises(ValueError, match=r"shape \(2, 4, 2\)"):
        core.step(np.zeros((4, 2)))
    bad = np.zeros((2, 4, 2))
    bad[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match="world 1 drone_3"):
        core.step(bad)
    with pytest.raises(ValueError, match="distinct"):
        core.reset_worlds(np.array([1, 1]), [np.random.default_rng(0)] * 2)


# --- the vector env ---------------------------------------------------------------------------------


@pytest.mark.parametrize("task", list(ENV_IDS))
def test_make_vec_gives_the_native_vector_env_with_batch_first_spaces(task):
    envs = gymnasium.make_vec(ENV_IDS[task], num_envs=4, vectorization_mode="vector_entry_point", n_drones=6)
    assert isinstance(envs, HerdVectorEnv)
    assert envs.num_envs == 4
    assert envs.observation_space.shape == (4, 6, 41)
    assert envs.action_space.shape == (4, 6, 2)
    assert envs.single_observation_space == HerdGymEnv(n_drones=6, task=task).observation_space
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (4, 6, 41) and obs.dtype == np.float32 and envs.observation_space.contains(obs)
    obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
    assert envs.observation_space.contains(obs)
    assert rewards.shape == (4, 6) and terminated.shape == (4,) and truncated.shape == (4,)
    assert infos["acted"].shape == (4, 6)
    assert set(infos["reward_terms"]) and all(v.shape == (4,) for v in infos["reward_terms"].values())
    assert envs.state().shape == (4, HerdGymEnv(n_drones=6).core.state_size)
    envs.close()


@pytest.mark.parametrize("task", ["aggregate", "track"])
def test_vector_env_equals_single_envs_through_terminations_and_autoreset(task):
    """World i of ``reset(seed=s)`` is the single env of ``reset(seed=s + i)``, and after its episode ends
    (a collision terminates it, or the time limit truncates it) the same-step autoreset continues it as
    the single env's next ``reset()``."""
    b, n = 4, 8
    envs = HerdVectorEnv(num_envs=b, n_drones=n, task=task, episode_seconds=1.5)
    singles = [HerdGymEnv(n_drones=n, task=task, episode_seconds=1.5) for _ in range(b)]
    obs, _ = envs.reset(seed=11)
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=11 + i)[0])
    rng = np.random.default_rng(0)
    layout = singles[0].core.layout
    ends = {"terminated": 0, "truncated": 0}
    for step in range(300):
        # half the time every drone dives at the negotiated centre (they collide), else random pushes
        rush = np.clip(40.0 * layout.get(obs, "centre_offset"), -4.0, 4.0)
        actions = (rush if step % 40 < 20 else random_actions(rng, (b, n, 2))).astype(np.float32)
        obs, rewards, terminated, truncated, infos = envs.step(actions)
        for i, env in enumerate(singles):
            o, r, te, tr, _ = env.step(actions[i])
            assert (te, tr) == (terminated[i], truncated[i])
            acted = infos["acted"][i]
            assert rewards[i][acted].mean() == pytest.approx(r, abs=1e-12)
            if te or tr:
                ends["terminated" if te else "truncated"] += 1
                assert infos["_final_obs"][i]
                np.testing.assert_array_equal(infos["final_obs"][i], o)
                o, _ = env.reset()
            np.testing.assert_array_equal(obs[i], o)
    assert ends["terminated"] >= 2 and ends["truncated"] >= 2, ends


def test_vector_env_seeding_is_reproducible_and_per_world():
    a = HerdVectorEnv(num_envs=3, n_drones=5)
    b = HerdVectorEnv(num_envs=3, n_drones=5)
    oa, _ = a.reset(seed=4)
    ob, _ = b.reset(seed=[4, 5, 6])
    np.testing.assert_array_equal(oa, ob)
    assert not np.array_equal(oa[0], oa[1])
    with pytest.raises(ValueError, match="seed"):
        a.reset(seed=[1, 2])


def test_vector_env_renders_one_chosen_world():
    envs = HerdVectorEnv(num_envs=2, n_drones=6, render_mode="rgb_array", render_size=(64, 48))
    envs.reset(seed=0)
    first, second = envs.render(0), envs.render(1)
    assert first.shape == (48, 64, 3) and first.dtype == np.uint8
    assert not np.array_equal(first, second)


# --- MuJoCo: every world's drones in one compiled model ---------------------------------------------


@pytest.mark.parametrize("task", ["aggregate", "mission"])
def test_mujoco_batch_equals_worlds_one_at_a_time(task):
    """All worlds' quadrotors share one model and one coordinate frame; drone-drone contacts are off, so
    worlds never touch. Free flight is bit for bit; the take-off (floor contacts, one constraint solve for
    the whole model) agrees to MuJoCo's own solver tolerance."""
    config = SwarmEnvConfig(backend="mujoco", n_drones=5, task=task, episode_seconds=2.0)

    def run(seeds: list[int]) -> np.ndarray:
        core = SwarmCore(config, n_worlds=len(seeds))
        obs, _ = core.reset([np.random.default_rng(s) for s in seeds])
        actors = [np.random.default_rng(50 + s) for s in seeds]
        frames = [obs]
        for _ in range(60):
            frames.append(core.step(np.stack([random_actions(r, (5, 2)) for r in actors])).obs)
        return np.array(frames)

    batch = run([0, 1, 2])
    for w in range(3):
        np.testing.assert_allclose(batch[:, w], run([w])[:, 0], rtol=0, atol=1e-9)


def test_mujoco_vector_env_autoresets_one_world_and_renders_only_it():
    envs = HerdVectorEnv(num_envs=2, backend="mujoco", n_drones=4, episode_seconds=0.4, render_mode="rgb_array",
                         render_size=(96, 72))
    single = HerdGymEnv(backend="mujoco", n_drones=4, episode_seconds=0.4)
    obs, _ = envs.reset(seed=3)
    np.testing.assert_allclose(obs[0], single.reset(seed=3)[0], atol=1e-9)
    zeros = np.zeros((2, 4, 2), np.float32)
    for step in range(30):  # the time limit ends both worlds at step 20; world 0 is compared throughout
        obs, _, terminated, truncated, infos = envs.step(zeros)
        o, _, te, tr, _ = single.step(zeros[0])
        assert (terminated[0], truncated[0]) == (te, tr)
        if te or tr:
            assert step == 19
            np.testing.assert_allclose(infos["final_obs"][0], o, atol=1e-9)
            o, _ = single.reset()
        np.testing.assert_allclose(obs[0], o, atol=1e-9)
    frame = envs.render(1)
    assert frame.shape == (72, 96, 3) and frame.std() > 1.0
    envs.close()


def test_mujoco_reset_of_one_world_leaves_the_other_flying_as_before():
    config = SwarmEnvConfig(backend="mujoco", n_drones=4, episode_seconds=5.0)
    core, twin = SwarmCore(config, n_worlds=2), SwarmCore(config, n_worlds=2)
    for c in (core, twin):
        c.reset([np.random.default_rng(0), np.random.default_rng(1)])
    actions = random_actions(np.random.default_rng(2), (2, 4, 2))
    for _ in range(15):
        core.step(actions)
        twin.step(actions)
    obs, _ = core.reset_worlds(np.array([1]), [np.random.default_rng(9)])
    fresh, _ = SwarmCore(config).reset([np.random.default_rng(9)])
    np.testing.assert_allclose(obs[0], fresh[0], atol=1e-9)
    for _ in range(15):
        np.testing.assert_array_equal(core.step(actions).obs[0], twin.step(actions).obs[0])


def test_readme_vector_env_example_runs_as_written():
    """The README's vector-env block, executed verbatim: 600 steps of 10 s episodes (500 steps), so every
    world is reset at least once, and the drones rushing at the centre collide and end some episodes early."""
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    start = readme.index("```python", readme.index("**Many swarms at once"))
    code = readme[start + len("```python"):readme.index("```", start + 3)]
    scope: dict = {}
    exec(compile(code, "README.md (vector env)", "exec"), scope)
    envs, state = scope["envs"], scope["state"]
    steps = envs.core.steps
    assert state.shape == (16, envs.core.state_size)
    assert np.all(steps < 600), "every world must have been reset at least once"
    assert np.any(steps != 100), "some episodes must have ended early (terminated), not only at the time limit"

"""The native TorchRL env (issue 12, item 1): specs that pass ``check_env_specs`` on both backends, masks and
dones of drones that leave, partial resets that leave the other worlds untouched, determinism per seed,
and the same numbers as the batched core and the Gymnasium vector env for the same seeds."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from torchrl.envs.utils import check_env_specs, step_mdp  # noqa: E402

import herdsim.envs  # noqa: E402
from herdsim.envs.core import SwarmCore  # noqa: E402
from herdsim.envs.swarm_env import SwarmEnvConfig  # noqa: E402
from herdsim.envs.torch_env import GROUP, HerdTorchRLEnv  # noqa: E402
from herdsim.envs.vector_env import HerdVectorEnv  # noqa: E402

B, N = 4, 8
CONFIG = {"n_drones": N, "episode_seconds": 4.0}  # 200 steps: episodes end inside a short rollout


def rush_policy(env: HerdTorchRLEnv):
    """Every drone flies flat out at its negotiated centre (obs[..., 4:6] = p̂ − p): they collide and leave."""
    high = env.full_action_spec[GROUP, "action"].space.high

    def policy(td):
        td.set((GROUP, "action"), (10.0 * td.get((GROUP, "observation"))[..., 4:6]).clamp(-high, high))
        return td

    return policy


def test_importing_the_envs_does_not_import_torch():
    code = "import sys, herdsim.envs; assert 'torch' not in sys.modules and 'torchrl' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_factory_is_not_shadowed_by_the_module_import():
    """The env's module (``herdsim.envs.torch_env``, imported above) has another name than the package's lazy
    factory, so importing it leaves ``herdsim.envs.torchrl_env`` the factory."""
    from herdsim.envs import torchrl_env

    for factory in (herdsim.envs.torchrl_env, torchrl_env):
        env = factory(n_worlds=3, n_drones=3)
        assert isinstance(env, HerdTorchRLEnv) and env.batch_size == (3,)


def test_specs_shapes_and_bounds():
    env = herdsim.envs.torchrl_env(n_worlds=B, **CONFIG)
    core = env.core
    assert env.batch_size == torch.Size([B])
    obs_spec = env.full_observation_spec[GROUP, "observation"]
    assert obs_spec.shape == (B, N, 41)
    act = env.full_action_spec[GROUP, "action"]
    assert act.shape == (B, N, core.act_dim)
    np.testing.assert_array_equal(act.space.low.numpy(), np.broadcast_to(core.action_low, (B, N, core.act_dim)))
    np.testing.assert_array_equal(act.space.high.numpy(), np.broadcast_to(core.action_high, (B, N, core.act_dim)))
    assert env.full_observation_spec[GROUP, "mask"].shape == (B, N)
    assert env.full_observation_spec["state"].shape == (B, core.state_size)
    assert env.full_reward_spec[GROUP, "reward"].shape == (B, N, 1)
    for key in ("done", "terminated", "truncated"):
        assert env.full_done_spec[key].shape == (B, 1)
        assert env.full_done_spec[GROUP, key].shape == (B, N, 1)
    assert set(env.reset_keys) == {"_reset", (GROUP, "_reset")}
    assert env.group_map == {GROUP: [f"drone_{i}" for i in range(N)]}


@pytest.mark.parametrize("backend, worlds, n", [("pointmass", 3, 5), ("mujoco", 2, 3)])
def test_check_env_specs(backend, worlds, n):
    env = herdsim.envs.torchrl_env(n_worlds=worlds, backend=backend, n_drones=n)
    check_env_specs(env, seed=0, break_when_any_done="both")
    td = env.rollout(5)
    assert td[GROUP, "observation"].shape == (worlds, 5, n, 41)
    assert td["next", GROUP, "reward"].isfinite().all()
    env.close()


def test_leaving_drones_masks_and_dones():
    """Rushing drones collide and leave: mask False and done/terminated True from the step they leave until
    their world resets; a world is done exactly when the core ends it (no drone left, or the time limit)."""
    env = herdsim.envs.torchrl_env(n_worlds=B, **CONFIG)
    env.set_seed(0)
    td = env.rollout(450, policy=rush_policy(env), break_when_any_done=False)
    nxt = td["next"]
    mask, mask_now = nxt[GROUP, "mask"], td[GROUP, "mask"]                   # (B, T, N)
    done, term, trunc = (nxt[GROUP, k].squeeze(-1) for k in ("done", "terminated", "truncated"))
    w_done, w_term, w_trunc = (nxt[k].squeeze(-1) for k in ("done", "terminated", "truncated"))  # (B, T)
    reward, obs = nxt[GROUP, "reward"].squeeze(-1), nxt[GROUP, "observation"]

    assert (~mask).any(), "no drone left: the rollout is too short to test anything"
    assert (w_done & w_term).any() and (w_done & w_trunc).any()  # both kinds of episode end happened
    assert (w_done.sum(1) >= 2).all()                             # every world ended and went on after a reset
    assert torch.equal(term, ~mask)
    assert torch.equal(done, term | trunc)
    assert not (trunc & term).any()
    assert torch.equal(w_done, w_term | w_trunc)
    assert torch.equal(w_term, (~mask).all(-1))
    assert torch.equal(trunc, w_trunc[..., None] & mask)
    assert torch.equal(w_done, done.all(-1))                      # a world is done when every drone is done

    # the step where a drone leaves: it acted (mask before True), it has a reward; afterwards nothing
    dead_before = ~mask_now
    assert (reward[dead_before] == 0).all()
    assert (obs[term & dead_before] == 0).all()
    left = mask_now & ~mask
    assert left.any() and reward[left].ne(0).any()
    # once gone, gone until the world resets: the next step's mask is this step's next mask, except after a reset
    carried = ~w_done[:, :-1, None].expand(-1, -1, N)
    assert torch.equal(mask_now[:, 1:][carried], mask[:, :-1][carried])
    assert mask_now[:, 1:][~carried].all()                        # a reset world starts with every drone live
    assert not td[GROUP, "done"][:, 1:][~carried].any()
    env.close()


def core_reference(config: SwarmEnvConfig, seed: int, actions: np.ndarray):
    """What the batched core gives for the same seeds and actions ``(B, T, N, act_dim)``, resetting a world
    (from its own generator) right after its episode ends, as the env's rollouts do."""
    b, steps = actions.shape[:2]
    core = SwarmCore(config, n_worlds=b)
    rngs = [np.random.default_rng(seed + i) for i in range(b)]
    obs, _ = core.reset(rngs)
    out = {"obs": [], "next_obs": [], "reward": [], "mask": [], "state": []}
    for t in range(steps):
        out["obs"].append(obs)
        result = core.step(actions[:, t])
        out["next_obs"].append(result.obs)
        out["reward"].append(result.reward.astype(np.float32))
        out["mask"].append(core.alive.copy())
        out["state"].append(core.state())
        obs = result.obs
        if result.ended.any():
            worlds = np.flatnonzero(result.ended)
            new, _ = core.reset_worlds(worlds, [rngs[w] for w in worlds])
            obs = obs.copy()
            obs[worlds] = new
    return {k: np.stack(v, axis=1) for k, v in out.items()}


def test_equals_the_core_through_episode_ends():
    env = herdsim.envs.torchrl_env(n_worlds=B, **CONFIG)
    env.set_seed(7)
    td = env.rollout(300, policy=rush_policy(env), break_when_any_done=False)
    assert td["next", "done"].any()
    ref = core_reference(env.config, 7, td[GROUP, "action"].numpy())
    np.testing.assert_array_equal(td[GROUP, "observation"].numpy(), ref["obs"])
    np.testing.assert_array_equal(td["next", GROUP, "observation"].numpy(), ref["next_obs"])
    np.testing.assert_array_equal(td["next", GROUP, "reward"].squeeze(-1).numpy(), ref["reward"])
    np.testing.assert_array_equal(td["next", GROUP, "mask"].numpy(), ref["mask"])
    np.testing.assert_array_equal(td["next", "state"].numpy(), ref["state"])


def test_equals_the_gymnasium_vector_env():
    """Same seeds, same actions: the vector env's observations, rewards and states (before any drone leaves:
    the vector env ends a world's episode at its first loss); the first observations of the PettingZoo env."""
    env = herdsim.envs.torchrl_env(n_worlds=B, **CONFIG)
    vec = HerdVectorEnv(num_envs=B, **CONFIG)
    env.set_seed(3)
    td = env.reset()
    obs, _ = vec.reset(seed=3)
    np.testing.assert_array_equal(td[GROUP, "observation"].numpy(), obs)
    np.testing.assert_array_equal(td["state"].numpy(), vec.state())
    for w in range(B):  # and world w is the PettingZoo env reset with seed 3 + w
        penv = herdsim.envs.parallel_env(**CONFIG)
        first, _ = penv.reset(seed=3 + w)
        np.testing.assert_array_equal(td[GROUP, "observation"][w].numpy(), np.stack(list(first.values())))
        np.testing.assert_array_equal(td["state"][w].numpy(), penv.state())
    rng = np.random.default_rng(0)
    for _ in range(40):
        action = rng.uniform(-0.5, 0.5, (B, N, 2)).astype(np.float32)
        td.set((GROUP, "action"), torch.from_numpy(action))
        td = env.step(td)
        obs, reward, terminated, truncated, _ = vec.step(action)
        assert not (terminated.any() or truncated.any())
        np.testing.assert_array_equal(td["next", GROUP, "observation"].numpy(), obs)
        np.testing.assert_array_equal(td["next", GROUP, "reward"].squeeze(-1).numpy(), reward.astype(np.float32))
        np.testing.assert_array_equal(td["next", "state"].numpy(), vec.state())
        assert td["next", GROUP, "mask"].all()
        td = step_mdp(td)


def test_partial_reset_leaves_other_worlds_untouched():
    envs = [herdsim.envs.torchrl_env(n_worlds=B, **CONFIG) for _ in range(2)]
    tds = []
    for env in envs:
        env.set_seed(11)
        tds.append(env.reset())
    rng = np.random.default_rng(1)
    for step in range(60):
        action = torch.from_numpy(rng.uniform(-4.0, 4.0, (B, N, 2)).astype(np.float32))
        for k, env in enumerate(envs):
            tds[k].set((GROUP, "action"), action.clone())
            tds[k] = step_mdp(env.step(tds[k]))
        if step == 29:  # reset world 1 of the first env only
            before = tds[0].clone()
            tds[0].set("_reset", torch.tensor([False, True, False, False])[:, None])
            tds[0] = envs[0].reset(tds[0])
            others = [0, 2, 3]
            for key in ((GROUP, "observation"), (GROUP, "mask"), "state", (GROUP, "done"), "done"):
                assert torch.equal(tds[0][key][others], before[key][others])
            assert tds[0][GROUP, "mask"][1].all() and not tds[0][GROUP, "done"][1].any()
            assert tds[0]["state"][1, -1] == 0  # the new episode's clock starts at 0
            assert not torch.equal(tds[0][GROUP, "observation"][1], before[GROUP, "observation"][1])
    others = [0, 2, 3]
    for key in ((GROUP, "observation"), (GROUP, "mask"), "state"):
        assert torch.equal(tds[0][key][others], tds[1][key][others])
    assert not torch.equal(tds[0]["state"][1], tds[1]["state"][1])


def test_deterministic_per_seed():
    def run(seed):
        env = herdsim.envs.torchrl_env(n_worlds=B, **CONFIG)
        env.set_seed(seed)
        torch.manual_seed(123)  # the random actions
        return env.rollout(250, break_when_any_done=False)

    a, b, c = run(5), run(5), run(6)
    assert (a == b).all()
    assert not torch.equal(a[GROUP, "observation"], c[GROUP, "observation"])
    # world i of seed s is world 0 of seed s + i
    env = herdsim.envs.torchrl_env(n_worlds=1, **CONFIG)
    env.set_seed(6)
    np.testing.assert_array_equal(env.reset()[GROUP, "observation"].numpy()[0], a[GROUP, "observation"][1, 0].numpy())


def test_collector_resets_done_worlds():
    from torchrl.collectors import Collector

    env = herdsim.envs.torchrl_env(n_worlds=B, **CONFIG)
    env.set_seed(0)
    collector = Collector(env, policy=None, frames_per_batch=B * 150, total_frames=B * 450)
    batches = list(collector)
    collector.shutdown()
    data = torch.cat(batches, dim=1)
    assert data.batch_size == (B, 450)
    assert data["next", "done"].any()
    ended = data["next", "done"][:, :-1].squeeze(-1)
    assert data[GROUP, "mask"][:, 1:][ended].all()  # the step after an episode end is a fresh start
    assert (data["state"][:, 1:, -1][ended] == 0).all()


def test_stepping_an_ended_world_without_reset_raises():
    env = herdsim.envs.torchrl_env(n_worlds=2, n_drones=3, episode_seconds=0.04)  # 2 steps
    td = env.reset()
    for _ in range(2):
        td = step_mdp(env.step(env.rand_action(td)))
    assert td["done"].all()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.rand_action(td))


def test_perf_script_runs(tmp_path, capsys):
    """``herdsim perf torchrl`` end to end on a tiny configuration (timings are printed, never asserted)."""
    from herdsim.scripts import perf_torchrl

    out = tmp_path / "perf.json"
    perf_torchrl.main(["--worlds", "2", "--drones", "3", "--seconds", "0.05", "--repeats", "1", "--json", str(out)])
    text = capsys.readouterr().out
    assert "native torchrl_env (B = 2)" in text and "PettingZooWrapper (1 world)" in text
    import json

    rows = json.loads(out.read_text())["rows"]
    assert {r["env"] for r in rows} == {"core", "native", "pettingzoo"}
    assert all(r["agent_steps_per_s"] > 0 for r in rows)


def test_group_reset_mask_resets_its_world():
    """A ``("drones", "_reset")`` mask without the root one resets the worlds where any of its drones is flagged."""
    env = herdsim.envs.torchrl_env(n_worlds=B, **CONFIG)
    env.set_seed(2)
    td = env.reset()
    for _ in range(5):
        td = step_mdp(env.step(env.rand_action(td)))
    before = td.clone()
    flags = torch.zeros(B, N, 1, dtype=torch.bool)
    flags[2, 3] = True
    td.set((GROUP, "_reset"), flags)
    td = env.reset(td)
    assert td["state"][2, -1] == 0 and (td["state"][[0, 1, 3], -1] > 0).all()
    assert torch.equal(td[GROUP, "observation"][[0, 1, 3]], before[GROUP, "observation"][[0, 1, 3]])


def test_readme_native_torchrl_example_runs_as_written():
    """The README's native-TorchRL block, executed verbatim: 500 steps of 32 worlds of 20 drones."""
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    start = readme.index("```python", readme.index("**TorchRL, native**"))
    code = readme[start + len("```python"):readme.index("```", start + 3)]
    scope: dict = {}
    exec(compile(code, "README.md (native TorchRL)", "exec"), scope)
    td = scope["td"]
    assert td["next", "drones", "reward"].shape == (32, 500, 20, 1)
    assert td["next", "drones", "reward"].isfinite().all()
    assert td["drones", "observation"].shape == (32, 500, 20, 41)

"""The README's RL-library examples (SB3 + SuperSuit, TorchRL, RLlib), each run long enough that drones are lost.

What differs from the README, and why, is in each test's docstring."""

import numpy as np
import pytest

from herdsim.envs import parallel_env


def test_stable_baselines3_ppo_with_supersuit_parameter_sharing():
    """The README's SB3 example, its env exactly as written (10 drones, default 30 s episodes, four copies
    seeded 0-3 in TeamEpisode without the team end), trained until drones have been lost; the copies differ.
    A lost drone's slot is done once and then reads zero observations and zero reward while its swarm flies on.

    Differs: PPO gets ``n_steps=512, batch_size=1024, n_epochs=1`` and ``total_timesteps`` one rollout
    (4 × 10 × 512 agent steps, 10 s of flight, shorter than an episode) instead of SB3's defaults and 100 000
    steps: the README's call trains 10 epochs over two rollouts of 81 920 samples, more than 3.5 CPU-minutes
    here. ``torch.manual_seed(0)`` makes the untrained policy, hence its losses, the same on every run.
    """
    sb3 = pytest.importorskip("stable_baselines3")
    torch = pytest.importorskip("torch")
    from stable_baselines3.common.callbacks import BaseCallback

    from herdsim.scripts.train import sb3_vec_env

    class Slots(BaseCallback):
        """Per step: which slots are done, and which read zero observations and reward."""

        def __init__(self) -> None:
            super().__init__()
            self.done: list[np.ndarray] = []
            self.blank: list[np.ndarray] = []

        def _on_step(self) -> bool:
            self.done.append(np.asarray(self.locals["dones"], dtype=bool).copy())
            self.blank.append(~np.asarray(self.locals["new_obs"]).any(axis=1) & (self.locals["rewards"] == 0))
            return True

    # --- as in the README ---
    vec = sb3_vec_env(copies=4, seed=0, backend="pointmass", n_drones=10, task="aggregate")  # copy i: seed 0 + i
    # --- reduced (see the docstring) ---
    starts = vec.reset().reshape(4, 10, -1)
    assert all(not np.allclose(starts[0], starts[k]) for k in range(1, 4)), "the copies start identical"
    torch.manual_seed(0)
    model = sb3.PPO("MlpPolicy", vec, device="cpu", n_steps=512, batch_size=1024, n_epochs=1)
    slots = Slots()
    model.learn(total_timesteps=4 * 10 * 512, callback=slots)
    assert model.num_timesteps == 4 * 10 * 512
    done, blank = np.array(slots.done), np.array(slots.blank)  # (512 steps, 40 slots)
    first = [int(np.argmax(done[:, k])) for k in range(40) if done[:, k].any()]
    assert first, "no drone was lost in one rollout: the test no longer covers agent loss"
    for k in (k for k in range(40) if done[:, k].any()):
        step = int(np.argmax(done[:, k]))
        swarm = slice(10 * (k // 10), 10 * (k // 10) + 10)
        assert not done[step, swarm].all(), f"slot {k}'s loss ended its whole swarm (team=False keeps it flying)"
        assert blank[step + 1:, k].all(), f"slot {k} reads a non-zero observation or reward after its drone was lost"
    actions, _ = model.predict(vec.reset(), deterministic=True)
    assert actions.shape == (40, 2) and np.isfinite(actions).all()
    vec.close()


def test_torchrl_pettingzoo_wrapper_checks_specs_and_rolls_out():
    """The README's TorchRL-through-PettingZoo example exactly as written (MuJoCo, 10 drones, ``rollout(100)``,
    ``done_on_any=False``), plus a point-mass episode of the same wrapper rolled out past the first lost drone
    (no drone leaves in the 2 s of the README's rollout): with ``done_on_any=False`` the swarm flies on
    without it, its mask off, instead of the whole episode ending at the first loss."""
    pytest.importorskip("torchrl")
    import torch
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    # --- as in the README ---
    env = PettingZooWrapper(env=parallel_env(backend="mujoco", n_drones=10), use_mask=True, done_on_any=False,
                            group_map={"swarm": [f"drone_{i}" for i in range(10)]}, categorical_actions=False)
    rollout = env.rollout(100)
    assert rollout["swarm", "observation"].shape == (100, 10, 41)
    assert rollout["next", "swarm", "reward"].isfinite().all()
    check_env_specs(env)
    env.close()

    # --- past the first lost drone ---
    agents = [f"drone_{i}" for i in range(10)]
    env = PettingZooWrapper(env=parallel_env(backend="pointmass", n_drones=10, seed=0), use_mask=True,
                            done_on_any=False, group_map={"swarm": agents}, categorical_actions=False)
    env.set_seed(0)
    torch.manual_seed(0)  # the random actions come from torch's generator
    rollout = env.rollout(1500)  # the whole 30 s episode at most
    terminated = rollout["next", "swarm", "terminated"].squeeze(-1)  # (T, 10)
    lost_at = terminated.any(dim=1).nonzero()
    assert lost_at.numel() > 0, "random actions must make drones collide and leave"
    first = int(lost_at[0])
    assert rollout.batch_size[0] > first + 10, "the episode must go on after the first loss"
    gone = terminated[first]
    assert not rollout["next", "swarm", "mask"][first + 1:, gone].any()  # a lost drone stays masked out
    assert rollout["next", "swarm", "reward"].isfinite().all()
    env.close()


def test_rllib_ppo_with_one_policy_for_every_drone():
    """The README's RLlib example exactly as written (10 drones, 10 s episodes, one PPO iteration of 2000
    env-steps shared by every drone, no remote env runners): drones collide and leave inside the
    iteration's four episodes, RLlib takes each one's end as that agent's own end (fewer agent-steps than
    env-steps) and the swarm flies on; the learner's losses are finite and the shared module acts for any
    drone. RLlib's exploration is random from run to run: where an iteration loses no drone the test trains up
    to two more (the README's example is one iteration)."""
    pytest.importorskip("ray.rllib")
    torch = pytest.importorskip("torch")

    # --- as in the README ---
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    import herdsim.envs

    register_env("herdsim", lambda config: ParallelPettingZooEnv(herdsim.envs.parallel_env(**config)))
    config = (PPOConfig()
              .environment("herdsim", env_config={"n_drones": 10, "episode_seconds": 10.0, "seed": 0})
              .multi_agent(policies={"drones"}, policy_mapping_fn=lambda agent_id, episode, **kw: "drones")
              .env_runners(num_env_runners=0, sample_timeout_s=None)  # the default timeout returns no samples
              .training(train_batch_size_per_learner=2000, minibatch_size=500, num_epochs=2))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        algo = config.build_algo()
        result = algo.train()      # agent-steps per drone: result["env_runners"]["num_agent_steps_sampled"]
        # --- checks ---
        for attempt in range(3):  # RLlib's exploration differs from run to run (the example seeds only the
            runners = result["env_runners"]  # env): after an iteration that lost no drone (it happened once),
            env_steps = int(runners["num_env_steps_sampled"])  # train another
            per_drone = {agent: int(steps) for agent, steps in runners["num_agent_steps_sampled"].items()}
            assert env_steps >= 2000 and runners["num_episodes"] >= 3
            assert sorted(per_drone) == sorted(f"drone_{i}" for i in range(10))
            if min(per_drone.values()) < env_steps or attempt == 2:
                break
            result = algo.train()
        assert min(per_drone.values()) < env_steps, "no drone left in 3 iterations: the test no longer covers loss"
        losses = result["learners"]["drones"]
        assert all(np.isfinite(float(losses[k])) for k in ("policy_loss", "vf_loss", "total_loss"))
        module = algo.get_module("drones")
        obs = torch.zeros(3, 41)
        out = module.forward_inference({"obs": obs})
        assert out["action_dist_inputs"].shape == (3, 4)  # mean and log-std of the 2-D acceleration
        algo.stop()
    finally:
        ray.shutdown()

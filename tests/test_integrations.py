"""The README's two RL-library examples, run as written (SB3 + SuperSuit, TorchRL)."""

import numpy as np
import pytest

from herdsim.envs import parallel_env


def test_stable_baselines3_ppo_with_supersuit_parameter_sharing():
    ss = pytest.importorskip("supersuit")
    sb3 = pytest.importorskip("stable_baselines3")
    penv = parallel_env(backend="pointmass", n_drones=10, task="aggregate", episode_seconds=2.0, seed=0)
    vec = ss.pettingzoo_env_to_vec_env_v1(penv)  # one policy shared by all drones
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="stable_baselines3")
    model = sb3.PPO("MlpPolicy", vec, n_steps=32, batch_size=64, n_epochs=1, device="cpu")  # seeded by the env
    model.learn(total_timesteps=640)
    actions, _ = model.predict(vec.reset(), deterministic=True)
    assert actions.shape == (20, 2) and np.isfinite(actions).all()
    vec.close()


def test_torchrl_pettingzoo_wrapper_checks_specs_and_rolls_out():
    pytest.importorskip("torchrl")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    agents = [f"drone_{i}" for i in range(10)]
    env = PettingZooWrapper(env=parallel_env(backend="pointmass", n_drones=10, task="aggregate"),
                            use_mask=True, group_map={"swarm": agents}, categorical_actions=False)
    check_env_specs(env)
    rollout = env.rollout(20)
    assert rollout["swarm", "observation"].shape == (20, 10, 41)
    assert rollout["next", "swarm", "reward"].isfinite().all()

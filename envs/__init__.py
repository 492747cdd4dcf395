"""herdsim.envs: backends (point-mass, MuJoCo), scenarios, tasks, metrics, environments, rendering.

Importing it registers the Gymnasium ids and nothing else; the OpenGL backend is chosen at the first render
(:mod:`herdsim.envs.render.rendering`).
"""

from herdsim.envs.benchmark.tasks import TASKS
from herdsim.envs.gym_env import HerdGymEnv, register_envs
from herdsim.envs.pettingzoo_env import HerdParallelEnv, env, parallel_env
from herdsim.envs.swarm_env import SwarmEnvConfig

register_envs()


def torchrl_env(n_worlds: int = 1, **config):
    """The native TorchRL env (:class:`herdsim.envs.torch_env.HerdTorchRLEnv`) of ``n_worlds`` worlds; keyword
    arguments: ``device``, ``config`` and the fields of ``SwarmEnvConfig``. Imports torch on the first call only."""
    from herdsim.envs.torch_env import HerdTorchRLEnv

    return HerdTorchRLEnv(n_worlds=n_worlds, **config)


__all__ = ["TASKS", "HerdGymEnv", "HerdParallelEnv", "SwarmEnvConfig", "env", "parallel_env", "register_envs",
           "torchrl_env"]

"""herdsim.envs: backends (point-mass, MuJoCo), scenarios, tasks, metrics, environments, rendering."""

from herdsim.envs.rendering import ensure_gl_backend

ensure_gl_backend()  # before anything imports mujoco: MuJoCo reads MUJOCO_GL when it is first imported

from herdsim.envs.gym_env import HerdGymEnv, register_envs  # noqa: E402
from herdsim.envs.pettingzoo_env import HerdParallelEnv, env, parallel_env  # noqa: E402
from herdsim.envs.swarm_env import SwarmEnvConfig  # noqa: E402
from herdsim.envs.tasks import TASKS  # noqa: E402

register_envs()

__all__ = ["TASKS", "HerdGymEnv", "HerdParallelEnv", "SwarmEnvConfig", "env", "parallel_env", "register_envs"]

"""herdsim.envs: backends (point-mass, MuJoCo), scenarios, tasks, metrics, environments, rendering."""

from herdsim.envs.rendering import ensure_gl_backend

ensure_gl_backend()  # before anything imports mujoco: MuJoCo reads MUJOCO_GL when it is first imported

# herdsim task "aggregate" as a BenchMARL task (herdsim.scripts.marl.HerdTask.AGGREGATE).
# env: keyword arguments of herdsim.envs.torchrl_env (fields of SwarmEnvConfig); the batch of worlds comes
# from the experiment (on/off_policy_n_envs_per_worker).
env:
  backend: pointmass
  task: aggregate
  n_drones: 20
  episode_seconds: 30.0
# Fixed observation and state normaliser: mean and variance of a calibration rollout (random actions in the
# action box, `calibration_worlds` worlds x `calibration_steps` steps, seeded by the experiment seed), then
# clipped to +-obs_clip. The exported actor holds the same numbers, so its actions match BenchMARL's.
calibration_worlds: 16
calibration_steps: 100
obs_clip: 10.0
# Rewards times reward_scale for training (BenchMARL's critics have no value normalisation). 1: the env's
# rewards. Tried once on MAPPO, n = 20, 17 min: 0.02 with gamma 0.995 scored -1.43 (collisions) against
# 0.037 for 1 with gamma 0.99 (one seed each; see the README).
reward_scale: 1.0

# herdsim task "track" as a BenchMARL task (herdsim.scripts.marl.HerdTask.TRACK); see aggregate.yaml.
env:
  backend: pointmass
  task: track
  n_drones: 20
  episode_seconds: 30.0
calibration_worlds: 16
calibration_steps: 100
obs_clip: 10.0
# Rewards times reward_scale for training (BenchMARL's critics have no value normalisation). 1: the env's
# rewards. Tried once on MAPPO, n = 20, 17 min: 0.02 with gamma 0.995 scored -1.43 (collisions) against
# 0.037 for 1 with gamma 0.99 (one seed each; see the README).
reward_scale: 1.0

# herdsim task "track" as a BenchMARL task (herdsim.scripts.marl.HerdTask.TRACK); see aggregate.yaml.
env:
  backend: pointmass
  task: track
  n_drones: 20
  episode_seconds: 30.0
calibration_worlds: 16
calibration_steps: 100
obs_clip: 10.0
# Rewards times reward_scale for training (BenchMARL's critics have no value normalisation: unscaled, the
# values of 30 s episodes are ~ -0.6 / (1 - gamma) = -120, and the critic's loss swamps the advantages).
reward_scale: 0.02

# herdsim task "track" as a BenchMARL task (herdsim.scripts.marl.HerdTask.TRACK); see aggregate.yaml.
env:
  backend: pointmass
  task: track
  n_drones: 20
  episode_seconds: 30.0
calibration_worlds: 16
calibration_steps: 100
obs_clip: 10.0

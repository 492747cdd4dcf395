# herdsim's overrides of BenchMARL's benchmarl/conf/experiment/base_experiment.yaml (the keys not set here
# keep BenchMARL's values). Frames are world-steps: one frame of an n-drone world is n agent-steps.
sampling_device: cpu
train_device: cpu
buffer_device: cpu
share_policy_params: true        # one actor for every drone (the exported MLPActor)
gamma: 0.99
lr: 0.0003
clip_grad_val: 5.0
max_n_frames: 100_000            # set from --total-steps (agent-steps / n)

on_policy_n_envs_per_worker: 32  # worlds of the batched env (--worlds)
on_policy_collected_frames_per_batch: 6400   # 32 worlds x 200 steps (4 s)
on_policy_minibatch_size: 800
on_policy_n_minibatch_iters: 4   # epochs over each batch

off_policy_n_envs_per_worker: 32
off_policy_collected_frames_per_batch: 1600  # 32 worlds x 50 steps
off_policy_n_optimizer_steps: 50
off_policy_train_batch_size: 256
off_policy_memory_size: 200_000
off_policy_init_random_frames: 0

evaluation: false                # herdsim evaluates the exported actor with its own harness at the end
render: false
loggers: [csv]
create_json: false
checkpoint_interval: 0
checkpoint_at_end: false

algo: oracle_sac
env_id: SocialRL/GazeControlNonLinear-v0
seed: 2
scale: cpu
n_timesteps: 250000
eval_freq: 15000
save_freq: 15000
hyperparams:
  learning_rate: 0.0003
  buffer_size: 250000
  learning_starts: 40000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 10
  gradient_steps: 1
  action_noise: null
  replay_buffer_class: null
  replay_buffer_kwargs: null
  optimize_memory_usage: false
  n_steps: 1
  ent_coef: auto
  target_update_interval: 1
  target_entropy: auto
  use_sde: false
  sde_sample_freq: -1
  use_sde_at_warmup: false
  stats_window_size: 100
  policy_kwargs:
    net_arch:
    - 128
    - 128
    - 128
  n_train_tasks: 400
  n_test_tasks: 20
  task_seed: 0
  policy: MlpPolicy
env_kwargs:
  task_encoding: values
n_envs: 1
n_explore_steps: 200
eval_posterior: product
eval_also: []
device: cpu
frozen_encoder: null
command:
- sweep.py
- --algos
- oracle_sac
- --envs
- SocialRL/GazeControlNonLinear-v0
- --seeds
- '2'
- --num-cpus
- '1'
- --continue
- -f
- /work/main/runs/oracle_values
- -params
- env_kwargs.task_encoding:values
versions:
  sb3_pearl: 0.1.0
  stable_baselines3: 2.9.2
  torch: 2.13.0+cpu
  gymnasium: 1.4.0
  numpy: 2.4.6
  python: 3.11.7
eval:
  n_explore_steps: 200
  posterior: product
  also: []
resolved:
  cpu: AMD EPYC

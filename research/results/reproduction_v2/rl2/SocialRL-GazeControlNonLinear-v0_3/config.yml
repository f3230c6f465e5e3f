algo: rl2
env_id: SocialRL/GazeControlNonLinear-v0
seed: 2
scale: cpu
n_timesteps: 250000
eval_freq: 15000
save_freq: 15000
hyperparams:
  n_train_tasks: 400
  n_test_tasks: 20
  task_seed: 0
  learning_rate: 0.0003
  n_steps: 12000
  batch_size: 3000
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  clip_range_vf: null
  normalize_advantage: true
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  use_sde: false
  sde_sample_freq: -1
  target_kl: null
  stats_window_size: 100
  policy_kwargs:
    lstm_hidden_size: 128
    net_arch: []
  policy: GRUPolicy
env_kwargs: {}
n_envs: 1
n_explore_steps: 200
eval_posterior: product
eval_also: []
device: cpu
frozen_encoder: null
command:
- sweep.py
- --algos
- rl2
- --envs
- SocialRL/GazeControlNonLinear-v0
- --seeds
- '2'
- --num-cpus
- '1'
- --continue
- -f
- /work/main/runs/reproduction_v2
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

algo: maml_ppo
env_id: SocialRL/GazeControlNonLinear-v0
seed: 2
scale: cpu
n_timesteps: 250000
eval_freq: 1
save_freq: 1
hyperparams:
  learning_rate: 0.003
  meta_batch_size: 10
  n_inner_episodes: 1
  n_outer_episodes: null
  inner_lr: 0.1
  n_inner_steps: 1
  n_outer_epochs: 5
  clip_range: 0.5
  gamma: 0.99
  gae_lambda: 1.0
  first_order: false
  baseline_reg_coeff: 1.0e-05
  n_train_tasks: 400
  n_test_tasks: 20
  task_seed: 0
  policy_kwargs:
    net_arch:
    - 64
    - 64
    log_std_init: -0.5
  policy: MlpPolicy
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
- maml_ppo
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

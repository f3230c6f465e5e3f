algo: rbf_pearl_fp
env_id: SocialRL/GazeControlNonLinear-v0
seed: 2
scale: cpu
n_timesteps: 250000
eval_freq: 3
save_freq: 3
hyperparams:
  latent_dim: 3
  meta_batch_size: 8
  batch_size: 128
  context_batch_size: 64
  kl_lambda: 0.01
  kl_reduction: sum
  learning_rate: 0.0003
  buffer_size: 3500
  tau: 0.005
  gamma: 0.99
  n_train_tasks: 400
  n_test_tasks: 20
  task_seed: 0
  n_initial_steps: 100
  n_tasks_per_iteration: 5
  n_prior_steps: 400
  n_posterior_steps: 0
  n_extra_posterior_steps: 600
  gradient_steps: 500
  ent_coef: auto
  target_update_interval: 1
  target_entropy: auto
  reward_scale: 5.0
  use_next_obs_in_context: true
  normalize_context_rewards: false
  precision: fp32
  freeze_encoder: false
  reward_decoder_coef: 0.0
  policy_kwargs:
    rbf_trainable: false
    rbf_range:
    - -4.0
    - 4.0
    net_arch:
    - 128
    - 128
    - 128
    encoder_net_arch:
    - 128
    - 128
    - 128
  stats_window_size: 100
  policy: RBFContextPolicy
env_kwargs: {}
n_envs: 5
n_explore_steps: 200
eval_posterior: product
eval_also:
- mean
device: cpu
frozen_encoder: null
command:
- sweep.py
- --algos
- rbf_pearl_fp
- --envs
- SocialRL/GazeControlNonLinear-v0
- --seeds
- '2'
- --eval-also
- mean
- --num-cpus
- '1'
- --continue
- -f
- /work/main/runs/reproduction_v2
- -params
- precision:fp32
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
  also:
  - mean
resolved:
  cpu: AMD EPYC
  precision: fp32
  precision_reason: set explicitly

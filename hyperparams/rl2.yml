# RL2: a GRU policy trained with PPO (sb3-contrib's RecurrentPPO) on trials of PEARL's meta-training
# tasks: each trial is --n-explore-steps steps (200, the paper's adaptation budget; inner episodes reset as
# they end) then one full episode, with the GRU state kept over the whole trial and reset between trials.
# Same training and test tasks (n_train_tasks, n_test_tasks, task_seed) and environment-step budget as
# the PEARL files at each scale, evaluations about as often on the step axis. A rollout holds 10 trials
# (n_steps = 10 x trial length), split into 4 minibatches, 5 epochs; PPO's clip 0.2, gae_lambda 0.95 (the
# RL2-PPO defaults of the meta-RL literature); one GRU of 128 (cpu) / 256 (paper) units each for actor
# and critic, then a linear head.
default:
  policy: GRUPolicy
  policy_kwargs:
    lstm_hidden_size: 128
    net_arch: []
  n_train_tasks: 400
  n_test_tasks: 20
  task_seed: 0
  learning_rate: 0.0003
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  paper:
    n_train_tasks: 100
    policy_kwargs:
      lstm_hidden_size: 256

SocialRL/PointRobot-v0:          # a trial: 200 + 20 steps
  n_timesteps: 90000
  eval_freq: 10000
  n_train_tasks: 40
  n_steps: 2200
  batch_size: 550
  paper:
    n_timesteps: 300000
    eval_freq: 25000
    n_train_tasks: 100

SocialRL/Racer-v0:               # a trial: 200 + 200 steps
  n_timesteps: 200000           # within 45 CPU min on one core without bf16 units (docs/training.md, "The cpu scale's cost")
  eval_freq: 10000
  n_steps: 4000
  batch_size: 1000
  paper:
    n_timesteps: 1100000
    eval_freq: 25000

SocialRL/GazeControl-v0:         # a trial: 200 + 1000 steps
  n_timesteps: 250000           # within 45 CPU min on one core without bf16 units (docs/training.md, "The cpu scale's cost")
  eval_freq: 15000
  n_steps: 12000
  batch_size: 3000
  paper:
    n_timesteps: 1600000
    eval_freq: 50000

SocialRL/GazeControlNonLinear-v0:
  n_timesteps: 250000
  eval_freq: 15000
  n_steps: 12000
  batch_size: 3000
  paper:
    n_timesteps: 1800000
    eval_freq: 50000

SocialRL/SocialNavigation-v0:    # a trial: 200 + 500 steps
  env_kwargs:
    observation: scaled       # [-1, 1] with headings as cos, sin: SAC reaches goals only so (nav_sac_probe)
  n_timesteps: 250000           # within 45 CPU min on one core without bf16 units (docs/training.md, "The cpu scale's cost")
  eval_freq: 7500
  n_steps: 7000
  batch_size: 1750
  paper:
    n_timesteps: 6000000
    eval_freq: 125000

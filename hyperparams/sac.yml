# SAC per task (the paper's "SAC needs more than 100x the environment steps" figure): one SB3 SAC per
# meta-test task over a long budget (n_timesteps per task), evaluated for one episode every eval_freq
# steps, with PEARL's gradient steps per environment step: gradient_steps / train_freq equals the PEARL
# files' gradient_steps / (n_tasks_per_iteration * (n_prior_steps + n_posterior_steps +
# n_extra_posterior_steps)) at each scale (tests/test_hyperparams.py checks it). first_test_tasks runs
# only the first k of PEARL's meta-test tasks (null: all).
default:
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [128, 128, 128]
  n_test_tasks: 20
  task_seed: 0
  first_test_tasks: 5
  buffer_size: 200000           # the longest paper-scale budget per task; SB3's default is 1e6
  learning_starts: 1000
  batch_size: 128
  learning_rate: 0.0003
  paper:
    policy_kwargs:
      net_arch: [300, 300, 300]
    first_test_tasks: null
    batch_size: 256
    train_freq: 5             # PEARL: 2000 gradient steps per 5 x 1000 steps
    gradient_steps: 2

SocialRL/PointRobot-v0:
  n_timesteps: 5000
  eval_freq: 250
  learning_starts: 100
  policy_kwargs:
    net_arch: [64, 64, 64]
  batch_size: 64
  train_freq: 2               # PEARL: 500 gradient steps per 5 x 200 steps
  gradient_steps: 1
  paper:
    n_timesteps: 20000
    eval_freq: 1000
    train_freq: 1             # PEARL: 1000 gradient steps per 5 x 200 steps
    gradient_steps: 1

SocialRL/Racer-v0:
  n_timesteps: 30000
  eval_freq: 1500
  train_freq: 4               # PEARL: 500 gradient steps per 5 x 400 steps
  gradient_steps: 1
  paper:
    n_timesteps: 100000
    eval_freq: 5000
    train_freq: 5
    gradient_steps: 2

SocialRL/GazeControl-v0:
  n_timesteps: 30000
  eval_freq: 1500
  train_freq: 10              # PEARL: 500 gradient steps per 5 x 1000 steps
  gradient_steps: 1
  paper:
    n_timesteps: 200000
    eval_freq: 10000
    train_freq: 5
    gradient_steps: 2

SocialRL/GazeControlNonLinear-v0:
  n_timesteps: 30000
  eval_freq: 1500
  train_freq: 10
  gradient_steps: 1
  paper:
    n_timesteps: 200000
    eval_freq: 10000
    train_freq: 5
    gradient_steps: 2

SocialRL/SocialNavigation-v0:
  env_kwargs:
    observation: scaled       # [-1, 1] with headings as cos, sin: SAC reaches goals only so (nav_sac_probe)
  n_timesteps: 30000
  eval_freq: 1500
  train_freq: 5               # PEARL: 500 gradient steps per 5 x 500 steps
  gradient_steps: 1
  paper:
    n_timesteps: 200000
    eval_freq: 10000
    train_freq: 5
    gradient_steps: 2

# oracle_sac and blind_sac: one SB3 SAC trained on PEARL's meta-training tasks (each episode one of them,
# drawn uniformly), told the task through its encoding (oracle_sac) or not (blind_sac), evaluated on
# PEARL's meta-test tasks without exploration. Both read this file.
# Matched to the PEARL files at each scale: the same training and test tasks (n_train_tasks, n_test_tasks,
# task_seed), the same environment-step budget, learning_starts = PEARL's initial steps over all tasks
# (n_train_tasks x n_initial_steps), PEARL's gradient steps per environment step (gradient_steps /
# train_freq; tests/test_hyperparams.py checks it), PEARL's networks, evaluations about as often on the
# step axis. The batch is SB3's default 256 at both scales: with PEARL's 8 x 128 samples per step the
# racer oracle took about 4 minutes per 2,500 gradient steps while three runs shared the 2 cores (about
# 100 ms a step; PEARL's whole cpu-scale step is 32.6 ms alone), too slow for a reference run.
default:
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [128, 128, 128]
  n_train_tasks: 400
  n_test_tasks: 20
  task_seed: 0
  buffer_size: 250000           # every step of the longest cpu-scale budget
  batch_size: 256
  learning_rate: 0.0003
  paper:
    n_train_tasks: 100
    policy_kwargs:
      net_arch: [300, 300, 300]
    buffer_size: 1000000
    train_freq: 5               # PEARL: 2000 gradient steps per 5 x 1000 steps
    gradient_steps: 2

SocialRL/PointRobot-v0:
  n_timesteps: 90000
  eval_freq: 10000              # PEARL: every 10 iterations of 5 x 200 steps
  n_train_tasks: 40
  learning_starts: 8000         # PEARL: 40 tasks x 200
  policy_kwargs:
    net_arch: [64, 64, 64]
  train_freq: 2                 # PEARL: 500 gradient steps per 5 x 200 steps
  gradient_steps: 1
  paper:
    n_timesteps: 300000
    eval_freq: 25000
    n_train_tasks: 100
    learning_starts: 20000
    train_freq: 1               # PEARL: 1000 gradient steps per 5 x 200 steps
    gradient_steps: 1

SocialRL/Racer-v0:
  n_timesteps: 200000
  eval_freq: 10000              # PEARL: every 5 iterations of 5 x 400 steps
  learning_starts: 40000        # PEARL: 400 tasks x 100
  train_freq: 4                 # PEARL: 500 gradient steps per 5 x 400 steps
  gradient_steps: 1
  paper:
    train_freq: 5             # the env's cpu keys sit above default.paper
    gradient_steps: 2
    n_timesteps: 1100000
    eval_freq: 25000
    learning_starts: 200000

SocialRL/GazeControl-v0:
  n_timesteps: 250000
  eval_freq: 15000              # PEARL: every 3 iterations of 5 x 1000 steps
  learning_starts: 40000        # PEARL: 400 tasks x 100
  train_freq: 10                # PEARL: 500 gradient steps per 5 x 1000 steps
  gradient_steps: 1
  paper:
    train_freq: 5             # the env's cpu keys sit above default.paper
    gradient_steps: 2
    n_timesteps: 1600000
    eval_freq: 50000
    learning_starts: 200000
    buffer_size: 500000         # 996 features: 4 GB

SocialRL/GazeControlNonLinear-v0:
  n_timesteps: 250000
  eval_freq: 15000
  learning_starts: 40000
  train_freq: 10
  gradient_steps: 1
  paper:
    train_freq: 5             # the env's cpu keys sit above default.paper
    gradient_steps: 2
    n_timesteps: 1800000
    eval_freq: 50000
    learning_starts: 200000
    buffer_size: 500000

SocialRL/SocialNavigation-v0:
  env_kwargs:
    observation: scaled       # [-1, 1] with headings as cos, sin: SAC reaches goals only so (nav_sac_probe)
  n_timesteps: 250000
  eval_freq: 7500               # PEARL: every 3 iterations of 5 x 500 steps
  learning_starts: 50000        # PEARL: 400 tasks x 125
  train_freq: 5                 # PEARL: 500 gradient steps per 5 x 500 steps
  gradient_steps: 1
  paper:
    train_freq: 5             # the env's cpu keys sit above default.paper
    gradient_steps: 2
    n_timesteps: 6000000
    eval_freq: 125000
    learning_starts: 200000

# The standard meta-RL benchmarks (docs/benchmarks.md): the references at PEARL's cpu-scale budgets, with
# PEARL's ratio of gradient steps to environment steps and its initial collection as learning_starts.
PEARLMujoco/HalfCheetahVel-v0: &pearl_mujoco_100_tasks
  n_timesteps: 200000
  n_train_tasks: 100             # PEARL's benchmark entries keep 100 tasks x 400
  eval_freq: 10000              # PEARL: every 5 iterations of 5 x 400 steps
  learning_starts: 40000        # PEARL: 100 tasks x 400
  train_freq: 4                 # PEARL: 500 gradient steps per 5 x 400 steps
  gradient_steps: 1

PEARLMujoco/AntGoal-v0: *pearl_mujoco_100_tasks

PEARLMujoco/HalfCheetahDir-v0: &pearl_mujoco_2_tasks
  n_timesteps: 100000
  n_train_tasks: 2
  n_test_tasks: 2
  eval_freq: 4000               # PEARL: every 5 iterations of 2 x 400 steps
  learning_starts: 2000         # PEARL: 2 tasks x 1000
  train_freq: 2                 # PEARL: 500 gradient steps per 2 x 400 steps (1.6 per step)
  gradient_steps: 1

PEARLMujoco/AntDir-v0: *pearl_mujoco_2_tasks

MetaWorldML1/reach-v3: &ml1
  n_timesteps: 400000
  n_train_tasks: 50
  eval_freq: 25000              # PEARL: every 5 iterations of 5 x 1000 steps
  learning_starts: 25000        # PEARL: 50 tasks x 500
  train_freq: 10                # PEARL: 500 gradient steps per 5 x 1000 steps
  gradient_steps: 1

MetaWorldML1/push-v3: *ml1

MetaWorldML1/pick-place-v3: *ml1

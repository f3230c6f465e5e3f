# SAC-200 (the paper's baseline): one SB3 SAC per meta-test task, trained on that task's first 200
# environment steps with many gradient steps per step, then evaluated for one episode. n_timesteps is
# per task. n_test_tasks and task_seed select PEARL's meta-test tasks (keep them equal to the PEARL
# files'). gradient_steps is the "strongly increased" updates per observation: 10 at the cpu
# scale, 20 at the paper scale (so 1,500 and 3,000 updates on 200 observations after learning_starts).
default:
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [128, 128, 128]
  n_timesteps: 200
  buffer_size: 200              # every observation fits; SB3's default of 1e6 rows would be reserved per task
  n_test_tasks: 20
  task_seed: 0
  learning_starts: 50
  batch_size: 128
  train_freq: 1
  gradient_steps: 10
  learning_rate: 0.0003
  paper:
    policy_kwargs:
      net_arch: [300, 300, 300]
    batch_size: 256
    gradient_steps: 20

SocialRL/PointRobot-v0:
  policy_kwargs:
    net_arch: [64, 64, 64]
  batch_size: 64

SocialRL/Racer-v0: {}
SocialRL/GazeControl-v0: {}
SocialRL/GazeControlNonLinear-v0: {}
SocialRL/SocialNavigation-v0:
  env_kwargs:
    observation: scaled       # [-1, 1] with headings as cos, sin: SAC reaches goals only so (nav_sac_probe)

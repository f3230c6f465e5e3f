# MAML-PPO: per meta-iteration, meta_batch_size training tasks; on each, n_inner_episodes episodes with
# theta, one functional policy-gradient step (inner_lr) against a linear baseline, n_outer_episodes
# episodes with theta'; then n_outer_epochs Adam steps on PPO's clipped objective (clip_range) of the
# post-update data, through the inner step (second order). Same training and test tasks and
# environment-step budget as the PEARL files at each scale. eval_freq counts meta-iterations.
# Paper scale: the literature's defaults (inner lr 0.1, one inner step, outer Adam 1e-3, meta-batch 20,
# clip 0.5, 10 episodes per task, 2 x 100 tanh networks). Cpu scale: PEARL's budgets pay for few such
# iterations (20 tasks x 20 racer episodes are 80,000 steps), so a meta-iteration is smaller (10 tasks,
# about 200 steps of inner data per task: the meta-test adapts from 200 steps), with a larger outer step
# and less initial action noise (learning_rate 3e-3, log_std_init -0.5). They were picked from a scratch
# comparison when MAML-PPO was written (not in the repository: the defaults needed 480,000 point-robot
# steps for an adapted -10.2, these settings 80,000); with them the point robot's cpu-scale run
# (train.py --algo maml_ppo) reaches -10.79 at 80,000 steps (research/results/onpolicy/).
default:
  policy: MlpPolicy
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -0.5
  n_train_tasks: 400
  n_test_tasks: 20
  task_seed: 0
  meta_batch_size: 10
  n_inner_episodes: 1
  inner_lr: 0.1
  n_inner_steps: 1
  n_outer_epochs: 5
  clip_range: 0.5
  learning_rate: 0.003
  gamma: 0.99
  gae_lambda: 1.0
  paper:
    n_train_tasks: 100
    policy_kwargs:
      net_arch: [100, 100]
      log_std_init: 0.0
    meta_batch_size: 20
    n_inner_episodes: 10
    learning_rate: 0.001

SocialRL/PointRobot-v0:          # 20-step episodes: 10 of them are the meta-test's 200 steps
  n_timesteps: 90000
  eval_freq: 5                   # 10 tasks x 20 episodes x 20 steps = 4,000 steps per iteration
  n_train_tasks: 40
  n_inner_episodes: 10
  paper:
    n_timesteps: 300000
    eval_freq: 5
    n_train_tasks: 100

SocialRL/Racer-v0:               # 200-step episodes
  n_timesteps: 200000           # within 45 CPU min on one core without bf16 units (docs/training.md, "The cpu scale's cost")
  eval_freq: 3                   # 4,000 steps per iteration
  paper:
    n_timesteps: 1100000
    eval_freq: 1
    n_inner_episodes: 10

SocialRL/GazeControl-v0:         # 1000-step episodes: the inner step sees 1000 steps, the meta-test 200
  n_timesteps: 250000           # within 45 CPU min on one core without bf16 units (docs/training.md, "The cpu scale's cost")
  eval_freq: 1                   # 20,000 steps per iteration
  paper:
    n_timesteps: 1600000
    eval_freq: 1
    n_inner_episodes: 10

SocialRL/GazeControlNonLinear-v0:
  n_timesteps: 250000           # within 45 CPU min on one core without bf16 units (docs/training.md, "The cpu scale's cost")
  eval_freq: 1
  paper:
    n_timesteps: 1800000
    eval_freq: 1
    n_inner_episodes: 10

SocialRL/SocialNavigation-v0:    # 500-step episodes
  env_kwargs:
    observation: scaled       # [-1, 1] with headings as cos, sin: SAC reaches goals only so (nav_sac_probe)
  n_timesteps: 250000           # within 45 CPU min on one core without bf16 units (docs/training.md, "The cpu scale's cost")
  eval_freq: 1                   # 10,000 steps per iteration
  paper:
    n_timesteps: 6000000
    eval_freq: 1
    n_inner_episodes: 10

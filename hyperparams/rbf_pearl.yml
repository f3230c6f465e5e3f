# RBF-PEARL: PEARL with a trainable RBF layer on z before the actor and each critic (the paper's method).
# Layers, each replacing the keys of the one before (policy_kwargs merged key by key):
#   default -> default.paper (--scale paper) -> env entry -> env entry.paper (--scale paper) -> -params
# The default (cpu) scale finishes in <= 45 min on 2 CPU cores; the paper scale uses the paper's task
# counts, networks and step budgets (../shared/ENVIRONMENTS.md section 5). The four PEARL files
# (rbf_pearl, rbf_pearl_fp, pearl, vanilla_pearl) differ only in policy and latent transform.
default:
  policy: RBFContextPolicy
  policy_kwargs:
    rbf_trainable: true
    rbf_range: [-4.0, 4.0]        # kl_lambda 0.01 spreads z to about +-3.7 (point-robot learning check)
    net_arch: [128, 128, 128]
    encoder_net_arch: [128, 128, 128]
  n_train_tasks: 400            # issue 19: 400 x 100 initial steps generalise better than 100 x 400 (research/results/generalisation)
  n_test_tasks: 20
  task_seed: 0
  buffer_size: 10000             # per task; a cpu-scale run collects far fewer steps per task
  meta_batch_size: 8
  batch_size: 128
  context_batch_size: 64
  kl_lambda: 0.01
  reward_scale: 5.0
  use_next_obs_in_context: true   # the paper's context is (s, a, r, s')
  learning_rate: 0.0003
  n_initial_steps: 100          # 40,000 initial steps, as 100 tasks x 400 were
  n_tasks_per_iteration: 5
  n_prior_steps: 200
  n_posterior_steps: 0
  n_extra_posterior_steps: 200
  gradient_steps: 500
  eval_freq: 5
  precision: auto               # bf16 where this CPU has bf16 units and it is faster, else fp32 (docs/performance.md)
  n_envs: 5                     # the iteration's 5 tasks collect side by side
  paper:
    precision: fp32             # bf16 parity is measured at the cpu scale only
    buffer_size: 100000
    policy_kwargs:
      rbf_range: [-3.0, 3.0]
      net_arch: [300, 300, 300]
      encoder_net_arch: [200, 200, 200]
    meta_batch_size: 16
    batch_size: 256
    context_batch_size: 100
    kl_lambda: 0.1
    n_train_tasks: 100
    n_initial_steps: 2000
    n_prior_steps: 400
    n_extra_posterior_steps: 600
    gradient_steps: 2000
    eval_freq: 10

# PEARL's sanity task (not in the paper); the cpu entry is the learning check's configuration.
SocialRL/PointRobot-v0:
  n_timesteps: 90000
  latent_dim: 5
  n_train_tasks: 40
  policy_kwargs:
    net_arch: [64, 64, 64]
    encoder_net_arch: [64, 64, 64]
  n_initial_steps: 200
  n_prior_steps: 100
  n_extra_posterior_steps: 100
  batch_size: 64
  context_batch_size: 32
  eval_freq: 10
  paper:
    n_timesteps: 300000
    n_train_tasks: 100
    n_initial_steps: 200
    n_prior_steps: 100
    n_extra_posterior_steps: 100
    gradient_steps: 1000
    eval_freq: 25

SocialRL/Racer-v0:
  n_timesteps: 200000           # within 45 CPU min in fp32 on one core without bf16 units (docs/training.md, "The cpu scale's cost")
  latent_dim: 3
  paper:
    n_timesteps: 1100000
    eval_freq: 5

SocialRL/GazeControl-v0:
  n_timesteps: 250000           # issue 19's budget grid: 817 at 150,000 -> 880 at 250,000 (400 tasks, last 5); within 45 CPU min in fp32 on one core without bf16 units (docs/training.md, "The cpu scale's cost")
  latent_dim: 3
  n_initial_steps: 100          # 400 tasks x 100 = 40,000 steps; a whole 1000-step episode each would spend 400,000
  buffer_size: 3500             # per task: the initial 100 + 3 rounds of 1000 (a task is drawn 0.5 times on average)
  n_prior_steps: 400
  n_extra_posterior_steps: 600
  eval_freq: 3
  paper:
    n_timesteps: 1600000
    n_initial_steps: 2000
    eval_freq: 10
    buffer_size: 20000           # 100 tasks x 20,000 x 996 features = 8 GB; a task collects about 18,000

SocialRL/GazeControlNonLinear-v0:
  n_timesteps: 250000           # issue 19's budget grid: 817 at 150,000 -> 880 at 250,000 (400 tasks, last 5); within 45 CPU min in fp32 on one core without bf16 units (docs/training.md, "The cpu scale's cost")
  latent_dim: 3
  n_initial_steps: 100          # 400 tasks x 100 = 40,000 steps; a whole 1000-step episode each would spend 400,000
  buffer_size: 3500             # per task: the initial 100 + 3 rounds of 1000 (a task is drawn 0.5 times on average)
  n_prior_steps: 400
  n_extra_posterior_steps: 600
  eval_freq: 3
  paper:
    n_timesteps: 1800000
    n_initial_steps: 2000
    eval_freq: 10
    buffer_size: 20000           # 100 tasks x 20,000 x 996 features = 8 GB; a task collects about 18,000

SocialRL/SocialNavigation-v0:
  env_kwargs:
    observation: scaled       # [-1, 1] with headings as cos, sin: SAC reaches goals only so (nav_sac_probe)
  n_timesteps: 250000           # within 45 CPU min in fp32 on one core without bf16 units (docs/training.md, "The cpu scale's cost")
  latent_dim: 5
  policy_kwargs:
    transform_units: 5
  n_initial_steps: 125          # 400 tasks x 125 = 50,000, as 100 x 500 were
  n_prior_steps: 250
  n_extra_posterior_steps: 250
  eval_freq: 3
  paper:
    n_timesteps: 6000000
    n_initial_steps: 2000
    n_prior_steps: 400
    n_extra_posterior_steps: 600
    eval_freq: 25

# The standard meta-RL benchmarks (docs/benchmarks.md; pip install -e ".[mujoco]" / ".[metaworld]").
# paper: the original PEARL code's configs/*.json for the MuJoCo families (500 iterations of 5 tasks); the
# PEARL paper has no Meta-World experiment, so ML1's paper scale is default.paper with its 50 + 50 goals.
# The cpu entries follow the racer's (the same 200-step horizon) with the original's latent size, on the
# 100 tasks x 400 initial steps they were measured with (before issue 19 moved the default to 400 x 100).
PEARLMujoco/HalfCheetahVel-v0:
  n_timesteps: 200000           # 18.5-18.6 CPU min in fp32 on the AMX Xeon (6 runs); ~26-27 on the AMD EPYC (its fp32 step costs 1.39-1.45 x; docs/benchmarks.md)
  latent_dim: 5
  n_train_tasks: 100
  n_initial_steps: 400
  paper:
    n_initial_steps: 2000       # the env's cpu keys sit above default.paper
    n_timesteps: 2700000        # 100 x 2000 initial steps + 500 iterations x 5 x (400 + 600)
    n_test_tasks: 30
    context_batch_size: 100
    eval_freq: 10

PEARLMujoco/HalfCheetahDir-v0:
  n_timesteps: 100000
  latent_dim: 5
  n_train_tasks: 2              # forward and backward; the test tasks are the same two
  n_test_tasks: 2
  meta_batch_size: 2
  n_tasks_per_iteration: 2
  n_initial_steps: 1000
  paper:
    n_timesteps: 5004000        # 2 x 2000 initial + 500 iterations x 5 x (1000 + 1000)
    n_initial_steps: 2000       # the env's cpu keys sit above default.paper
    n_tasks_per_iteration: 5
    n_prior_steps: 1000
    n_extra_posterior_steps: 1000
    context_batch_size: 256
    eval_freq: 10

PEARLMujoco/AntDir-v0:
  n_timesteps: 100000
  latent_dim: 5
  n_train_tasks: 2              # forward and backward (the paper's Ant-Fwd-Back)
  n_test_tasks: 2
  meta_batch_size: 2
  n_tasks_per_iteration: 2
  n_initial_steps: 1000
  paper:
    n_timesteps: 2504000        # 2 x 2000 initial + 500 iterations x 5 x (400 + 600)
    n_initial_steps: 2000
    n_prior_steps: 400
    n_extra_posterior_steps: 600
    n_tasks_per_iteration: 5
    gradient_steps: 4000
    context_batch_size: 256
    eval_freq: 10

PEARLMujoco/AntGoal-v0:
  n_timesteps: 200000
  latent_dim: 5
  n_train_tasks: 100
  n_initial_steps: 400
  paper:
    n_initial_steps: 2000       # the env's cpu keys sit above default.paper
    n_timesteps: 2800000        # 150 x 2000 initial + 500 iterations x 5 x (400 + 600)
    n_train_tasks: 150
    n_test_tasks: 30
    kl_lambda: 1.0
    meta_batch_size: 10
    gradient_steps: 4000
    context_batch_size: 256
    eval_freq: 10

MetaWorldML1/reach-v3: &ml1
  n_timesteps: 400000           # 26.7 (25-28) CPU min in fp32 on the AMX Xeon (RBF-PEARL seeds 0-2, plots compute); ~37-41 on the AMD EPYC (x 1.39-1.45, estimated)
  latent_dim: 5
  n_train_tasks: 50             # ML1's 50 training goals; the test tasks come from its 50 held-out goals
  n_initial_steps: 500          # one 500-step episode per goal
  n_prior_steps: 500
  n_extra_posterior_steps: 500
  paper:
    n_test_tasks: 50
    n_timesteps: 2600000        # 50 x 2000 initial + 500 iterations x 5 x (400 + 600)
    n_initial_steps: 2000
    n_prior_steps: 400
    n_extra_posterior_steps: 600

MetaWorldML1/push-v3: *ml1

MetaWorldML1/pick-place-v3: *ml1

# Reference levels of the meta-test return on each env's 20 test tasks (task_seed 0), with the meta-test's
# start states (task i reset with seed i). train.py prints them next to a run's final meta-test, so that
# a reader sees whether the run adapted. Each entry names the command that measured it.
SocialRL/PointRobot-v0:
  task_blind: -15.9   # hand-written policy that drives to the origin, the best without the task
  oracle: -6.4        # hand-written policy that drives to the goal
  source: python -m research.scripts.reference_policies (docs/environments.md)
SocialRL/Racer-v0:
  task_blind: 47.3
  oracle: 73.2
  source: train.py --algo blind_sac / oracle_sac on 400 training tasks (today's cpu scale), 3 seeds each, final meta-test (research/results/reproduction_v2)
SocialRL/GazeControl-v0:
  task_blind: 863
  oracle: 963
  source: train.py --algo blind_sac / oracle_sac on 400 training tasks for 250,000 steps (today's cpu scale), 3 seeds each, final meta-test (research/results/reproduction_v2)
SocialRL/GazeControlNonLinear-v0:
  task_blind: -124
  oracle: -61
  source: train.py --algo blind_sac / oracle_sac, 1 seed each, final meta-test (docs/results.md); measured at the cpu scale before issue 19 (100 training tasks, 150,000 steps), to be replaced from research/results/reproduction_v2
SocialRL/SocialNavigation-v0:
  task_blind: 7.4
  oracle: 18.6
  source: train.py --algo blind_sac (1 seed) / oracle_sac (2 seeds), final meta-test (docs/results.md); measured at the cpu scale before issue 19 (100 training tasks), to be replaced from research/results/reproduction_v2

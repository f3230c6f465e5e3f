# The CPU of each run that did not record it in config.yml (runs started before train.py wrote
# resolved.cpu for every algorithm, 2026-12-19), as the sessions that ran them noted it in the state
# table of README.md. research/scripts/reproduction_state.py reads it, and refuses a run that records
# a CPU other than the one noted here.
# SAC-200's runs, carried over from the first grid, are not listed: their CPU was not noted.
blind_sac/SocialRL-Racer-v0_1: Intel(R) Xeon(R) Processor
blind_sac/SocialRL-Racer-v0_2: Intel(R) Xeon(R) Processor
blind_sac/SocialRL-Racer-v0_3: Intel(R) Xeon(R) Processor
oracle_sac/SocialRL-Racer-v0_1: Intel(R) Xeon(R) Processor
oracle_sac/SocialRL-Racer-v0_2: Intel(R) Xeon(R) Processor
oracle_sac/SocialRL-Racer-v0_3: Intel(R) Xeon(R) Processor
blind_sac/SocialRL-GazeControl-v0_1: Intel(R) Xeon(R) Processor
blind_sac/SocialRL-GazeControl-v0_2: AMD EPYC
blind_sac/SocialRL-GazeControl-v0_3: AMD EPYC
oracle_sac/SocialRL-GazeControl-v0_1: Intel(R) Xeon(R) Processor
oracle_sac/SocialRL-GazeControl-v0_2: AMD EPYC
oracle_sac/SocialRL-GazeControl-v0_3: AMD EPYC
blind_sac/SocialRL-SocialNavigation-v0_1: AMD EPYC
oracle_sac/SocialRL-SocialNavigation-v0_1: AMD EPYC
blind_sac/SocialRL-GazeControlNonLinear-v0_1: AMD EPYC
oracle_sac/SocialRL-GazeControlNonLinear-v0_1: AMD EPYC

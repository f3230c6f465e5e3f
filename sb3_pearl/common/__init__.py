"""What every meta-learner of sb3-pearl shares: the task protocol and task sets, the one meta-test loop,
the callbacks and their ``evaluations.npz`` writer, the non-finite guards, argument validation, atomic
files and safe storage."""

"""``train.py --algo rl2``: train RL2 in a run folder with meta-tests and checkpoints, or resume it.

Meta-tests run every ``eval_freq`` environment steps on the model's test tasks with
:func:`~sb3_pearl.rl2.rl2.evaluate_rl2` (exploration trial, then one deterministic episode from the
start state of PEARL's meta-test) into ``evaluations.npz``. Checkpoints (model and random states; an
on-policy model has no replay buffer) are taken at the first rollout start after every ``save_freq``
steps, where the previous rollout's update is in the weights; a resumed run starts a fresh trial there.
"""

from __future__ import annotations

from sb3_pearl.common.callbacks import PeriodicEvalCallback
from sb3_pearl.rl2.rl2 import RL2, evaluate_rl2
from sb3_pearl_zoo.training_job import TrainingJob, train_sb3_model


def train_rl2(job: TrainingJob) -> RL2:
    """Train RL2 (``job.kwargs``: its constructor arguments) in ``job.run_dir``, or continue it.

    ``n_timesteps`` counts environment steps in all (trials on the training tasks), ``eval_freq`` the
    environment steps between meta-tests and ``save_freq`` those between checkpoints (0: none).
    """
    make_env = job.config.make_env
    eval_env = make_env()
    evaluation = PeriodicEvalCallback(
        lambda model: evaluate_rl2(model, env=eval_env, tasks=model.test_tasks, seed=job.eval_seed),
        job.config.eval_freq,
        str(job.run_dir),
        label="meta_return",
        verbose=job.verbose,
    )
    model = train_sb3_model(job, lambda: job.build(RL2, make_env()), evaluation, checkpoint_at="rollout_start")
    return model  # type: ignore[return-value]

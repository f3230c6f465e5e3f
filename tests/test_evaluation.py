"""The meta-test of every algorithm: the one meta-test loop (sb3_pearl.common.evaluation.meta_test: waves, seeds,
result shapes); PEARL's evaluate_meta (seeded, the batched meta-test gives the sequential returns),
evaluate_meta_estimates (z estimates) and MetaEvalCallback (the evaluations.npz layout); RL2's and MAML-PPO's
seeded meta-tests and MAML-PPO's evaluation log."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import tiny_maml_kwargs, tiny_pearl_kwargs, tiny_rl2
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

import envs  # noqa: F401
from sb3_pearl import PEARL, MetaEvalCallback, evaluate_meta
from sb3_pearl.common.evaluation import POLICY, meta_test
from sb3_pearl.common.tasks import TaskProtocolError
from sb3_pearl.maml_ppo import MAMLPPO, MAMLEvalCallback, evaluate_maml
from sb3_pearl.rl2 import evaluate_rl2

POINT = "SocialRL/PointRobot-v0"
EPISODE = 20  # the point robot's episode length


def vec_env(width: int) -> DummyVecEnv:
    return DummyVecEnv([lambda: gym.make(POINT) for _ in range(width)])


def recording_wave(calls: list):
    """A wave that scores each sub-env by (its task's first goal coordinate, its seed) and records the call."""

    def evaluate_wave(env, seed):
        tasks = env.env_method("get_task")
        calls.append((len(tasks), seed))
        seeds = [np.nan if seed is None else seed + index for index in range(env.num_envs)]
        returns = np.array([[float(np.ravel(task)[0]), seeds[index]] for index, task in enumerate(tasks)])
        return {POLICY: (returns, np.ones_like(returns, dtype=np.int64))}

    return evaluate_wave


# -- the one meta-test loop -------------------------------------------------------------------------------
@pytest.mark.parametrize("width", [1, 3, 7])
def test_task_i_gets_seed_plus_i_whatever_the_width(width):
    tasks = gym.make(POINT).unwrapped.sample_tasks(7, 0)
    calls = []
    returns, lengths = meta_test(vec_env(width), tasks, recording_wave(calls), n_eval_episodes=2, seed=100)[POLICY]
    assert returns.shape == lengths.shape == (7, 2)
    np.testing.assert_array_equal(returns[:, 1], 100 + np.arange(7))
    np.testing.assert_array_equal(returns[:, 0], [float(np.ravel(task)[0]) for task in tasks])
    assert [seed for _, seed in calls] == list(range(100, 107, width))


def test_a_partial_last_wave_keeps_only_its_tasks():
    tasks = gym.make(POINT).unwrapped.sample_tasks(5, 1)
    returns, _ = meta_test(vec_env(3), tasks, recording_wave([]), n_eval_episodes=2, seed=None)[POLICY]
    assert returns.shape == (5, 2) and np.isnan(returns[:, 1]).all()


def test_bad_input_is_refused():
    tasks = gym.make(POINT).unwrapped.sample_tasks(2, 0)
    with pytest.raises(ValueError, match="n_eval_episodes must be >= 1, got 0"):
        meta_test(vec_env(1), tasks, recording_wave([]), n_eval_episodes=0)
    with pytest.raises(TaskProtocolError, match="does not implement the task protocol"):
        meta_test(gym.make("Pendulum-v1"), tasks, recording_wave([]))
    with pytest.raises(ValueError, match="tasks is empty: a meta-test needs at least one task"):
        meta_test(vec_env(1), [], recording_wave([]))


def test_a_meta_test_callback_without_tasks_is_refused_when_training_starts(point_env):
    model = MAMLPPO("MlpPolicy", point_env, **tiny_maml_kwargs(n_test_tasks=0))
    with pytest.raises(ValueError, match=r"The model has no test tasks \(n_test_tasks=0\)"):
        model.learn(total_timesteps=200, callback=MAMLEvalCallback(gym.make(POINT), n_explore_steps=30))
    assert model.num_timesteps == 0


# -- PEARL: evaluate_meta, evaluate_meta_estimates, MetaEvalCallback (trained_model: conftest.py) ---------
@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"posterior": "prodcut"}, ValueError, "Unknown posterior 'prodcut'; allowed: mean, product"),
        ({"extra_posteriors": ("mean", "nope")}, ValueError, "Unknown posterior 'nope'"),
        ({"n_explore_steps": 0}, ValueError, "n_explore_steps must be >= 1: PEARL infers z from them, got 0"),
        ({"n_eval_episodes": 0}, ValueError, "n_eval_episodes must be >= 1, got 0"),
        ({"tasks": []}, ValueError, "tasks is empty"),
        ({"eval_env": "CartPole-v1"}, TaskProtocolError, "does not implement the task protocol"),
    ],
)
def test_the_meta_test_callback_refuses_bad_arguments_when_built(kwargs, error, message):
    kwargs = dict(kwargs)
    eval_env = gym.make(kwargs.pop("eval_env", POINT))
    with pytest.raises(error, match=message):
        MetaEvalCallback(eval_env, **kwargs)


def test_a_meta_test_env_of_other_spaces_is_refused_before_any_step(point_env):
    model = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs())
    callback = MetaEvalCallback(gym.make("SocialRL/GazeControl-v0"))
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        model.learn(total_timesteps=300, callback=callback)
    assert model.num_timesteps == 0


def test_evaluate_meta_and_callback_write_evaluations(point_env, tmp_path):
    model = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs())
    callback = MetaEvalCallback(
        gym.make("SocialRL/PointRobot-v0"), eval_freq=1, n_explore_steps=20, log_path=str(tmp_path)
    )
    model.learn(total_timesteps=300, callback=callback)
    data = np.load(tmp_path / "evaluations.npz")
    assert data["timesteps"].tolist() == [240, 320]
    assert data["iterations"].tolist() == [1, 2]
    assert data["results"].shape == data["ep_lengths"].shape == (2, 2)
    assert data["task_returns"].shape == (2, 2, 1)
    assert (data["ep_lengths"] == 20).all()
    z_before = model.policy.z.clone()
    returns, lengths = evaluate_meta(model, point_env, model.test_tasks, n_explore_steps=20, n_eval_episodes=2, seed=0)
    assert returns.shape == lengths.shape == (2, 2)
    assert th.equal(z_before, model.policy.z)
    again, _ = evaluate_meta(model, point_env, model.test_tasks, n_explore_steps=20, n_eval_episodes=2, seed=0)
    np.testing.assert_array_equal(returns, again)


def test_an_estimates_score_does_not_depend_on_which_estimate_is_the_runs_own(point_env):
    from sb3_pearl.pearl.evaluation import evaluate_meta_estimates

    model = PEARL("RBFContextPolicy", point_env, **tiny_pearl_kwargs())
    model.learn(240)
    kwargs = dict(n_explore_steps=20, seed=0)
    product_first = evaluate_meta_estimates(model, point_env, model.test_tasks, ["product", "mean"], **kwargs)
    mean_first = evaluate_meta_estimates(model, point_env, model.test_tasks, ["mean", "product"], **kwargs)
    for estimate in ("product", "mean"):
        np.testing.assert_array_equal(product_first[estimate][0], mean_first[estimate][0])
    assert not np.array_equal(product_first["product"][0], product_first["mean"][0])


@pytest.mark.parametrize("posterior", ["mean", "product"])
@pytest.mark.parametrize("deterministic", [True, False])
def test_batched_meta_test_gives_the_sequential_returns(trained_model, posterior, deterministic):
    """Each task's exploration and evaluation are seeded per task, so the VecEnv's width changes nothing."""
    settings = dict(n_explore_steps=30, n_eval_episodes=2, posterior=posterior, deterministic=deterministic, seed=11)
    tasks = trained_model.test_tasks
    sequential = evaluate_meta(trained_model, gym.make(POINT), tasks, **settings)
    for width in (5, 3):  # all tasks at once, and waves of 3 and 2 (one sub-env idle)
        batched = evaluate_meta(trained_model, make_vec_env(POINT, n_envs=width), tasks, **settings)
        np.testing.assert_allclose(batched[0], sequential[0], rtol=1e-4)
        np.testing.assert_array_equal(batched[1], sequential[1])


def test_a_meta_test_without_tasks_is_refused(trained_model):
    with pytest.raises(ValueError, match="tasks is empty: a meta-test needs at least one task"):
        evaluate_meta(trained_model, gym.make(POINT), [])


def test_estimates_of_one_exploration_share_it_and_online_follows_the_posterior(trained_model):
    vec_env = make_vec_env(POINT, n_envs=3)
    for index, task in enumerate(trained_model.test_tasks[:3]):
        vec_env.env_method("set_task", task, indices=[index])
    short = trained_model.infer_z_estimates(vec_env, 20, ("mean", "product", "sample", "online"), seed=5)
    for estimate in ("mean", "product"):
        th.testing.assert_close(short[estimate], trained_model.infer_z(vec_env, 20, estimate, seed=5))
    assert not th.allclose(short["sample"], short["product"])
    # The point robot's episodes last 20 steps: within one episode the online exploration is the prior one,
    # so its posterior draw is the sample estimate's; over two episodes it explores with a posterior z.
    th.testing.assert_close(short["online"], short["sample"])
    longer = trained_model.infer_z_estimates(vec_env, 40, ("sample", "online"), seed=5)
    assert not th.allclose(longer["online"], longer["sample"])
    with pytest.raises(ValueError, match="allowed: mean, product, sample, online"):
        trained_model.infer_z_estimates(vec_env, 20, ("median",))


def test_scoring_several_estimates_gives_each_one_its_own_meta_test(trained_model):
    from sb3_pearl.pearl.evaluation import evaluate_meta_estimates

    settings = dict(n_explore_steps=30, n_eval_episodes=1, seed=3)
    tasks = trained_model.test_tasks
    scored = evaluate_meta_estimates(
        trained_model, make_vec_env(POINT, n_envs=5), tasks, ("mean", "online"), **settings
    )
    for estimate in ("mean", "online"):
        alone = evaluate_meta(trained_model, gym.make(POINT), tasks, posterior=estimate, **settings)
        np.testing.assert_allclose(scored[estimate][0], alone[0], rtol=1e-4)


def test_the_meta_test_callback_saves_every_estimate_and_the_plots_read_each(trained_model, tmp_path):
    from stable_baselines3.common.callbacks import CallbackList

    from sb3_pearl import MetaEvalCallback
    from sb3_pearl_zoo.plots.runs import PlotError, load_evaluations

    callback = MetaEvalCallback(
        make_vec_env(POINT, n_envs=5),
        n_explore_steps=20,
        log_path=str(tmp_path),
        posterior="mean",
        extra_posteriors=("product", "sample"),
        verbose=0,
    )
    CallbackList([callback]).init_callback(trained_model)
    for evaluation in range(1, 3):
        callback.num_timesteps = 100 * evaluation  # as if training had advanced between the meta-tests
        callback.on_iteration_end()
    with np.load(tmp_path / "evaluations.npz") as data:
        assert data["task_returns_product"].shape == data["task_returns_sample"].shape == (2, 5, 1)
        own = data["task_returns"]
    product = load_evaluations(tmp_path, "rbf_pearl", posterior="product")
    np.testing.assert_allclose(
        product.task_returns, np.load(tmp_path / "evaluations.npz")["task_returns_product"][..., 0]
    )
    np.testing.assert_allclose(load_evaluations(tmp_path, "rbf_pearl", posterior="mean").task_returns, own[..., 0])
    with pytest.raises(PlotError, match="no meta-test with the 'online' z estimate; it scored mean, product, sample"):
        load_evaluations(tmp_path, "rbf_pearl", posterior="online")
    with pytest.raises(ValueError, match="name each estimate once"):
        MetaEvalCallback(gym.make(POINT), posterior="mean", extra_posteriors=("mean",))


# -- RL2 --------------------------------------------------------------------------------------------------
def test_meta_test_is_reproducible_and_leaves_the_global_random_state():
    model = tiny_rl2()
    th.manual_seed(123)
    returns, lengths = evaluate_rl2(model, gym.make(POINT), model.test_tasks, seed=0)
    after = th.rand(1)
    th.manual_seed(123)
    again, _ = evaluate_rl2(model, gym.make(POINT), model.test_tasks, seed=0)
    assert th.equal(after, th.rand(1))
    assert returns.shape == lengths.shape == (2, 1) and np.all(lengths == EPISODE)
    np.testing.assert_array_equal(returns, again)


# -- MAML-PPO ---------------------------------------------------------------------------------------------
def test_evaluate_maml_restores_theta_and_is_seeded(maml_model):
    eval_env = gym.make(POINT)
    obs = np.zeros((1, 2), dtype=np.float32)
    before, _ = maml_model.predict(obs, deterministic=True)
    returns, lengths = evaluate_maml(maml_model, eval_env, maml_model.test_tasks, n_explore_steps=30, seed=0)
    again, _ = evaluate_maml(maml_model, eval_env, maml_model.test_tasks, n_explore_steps=30, seed=0)
    assert returns.shape == lengths.shape == (2, 1)
    assert (lengths == EPISODE).all()
    np.testing.assert_array_equal(returns, again)
    assert maml_model.adapted_parameters is None
    np.testing.assert_array_equal(maml_model.predict(obs, deterministic=True)[0], before)


def test_evaluations_npz_has_the_evaluation_log_layout(maml_model, tmp_path):
    evaluation = MAMLEvalCallback(gym.make(POINT), eval_freq=1, n_explore_steps=30, log_path=str(tmp_path), verbose=0)
    maml_model.learn(total_timesteps=300, callback=evaluation)
    with np.load(tmp_path / "evaluations.npz") as data:
        assert set(data.files) == {"timesteps", "iterations", "results", "ep_lengths", "task_returns"}
        np.testing.assert_array_equal(data["timesteps"], [160, 320])
        np.testing.assert_array_equal(data["iterations"], [1, 2])
        assert data["task_returns"].shape == (2, 2, 1)
        assert data["results"].shape == data["ep_lengths"].shape == (2, 2)
        assert (data["ep_lengths"] == EPISODE).all()
        np.testing.assert_array_equal(data["results"], data["task_returns"].reshape(2, 2))


# -- success rates: where the env reports success, every meta-test records each episode's ---------------
class SucceedsFrom(gym.Wrapper):
    """The point robot reporting ``info["is_success"]``: true from step ``first`` of each episode on."""

    def __init__(self, env: gym.Env, first: int):
        super().__init__(env)
        self.first, self.steps = first, 0

    def reset(self, **kwargs):
        self.steps = 0
        return super().reset(**kwargs)

    def step(self, action):
        observation, reward, terminated, truncated, info = super().step(action)
        self.steps += 1
        return observation, reward, terminated, truncated, {**info, "is_success": self.steps >= self.first}


def success_envs(first: int | None, width: int) -> DummyVecEnv:
    def make() -> gym.Env:
        env = gym.make(POINT)
        return env if first is None else SucceedsFrom(env, first)

    return DummyVecEnv([make] * width)


@pytest.mark.parametrize(("first", "expected"), [(5, 1.0), (EPISODE + 1, 0.0), (None, None)])
def test_pearls_meta_test_scores_each_episodes_success(trained_model, first, expected):
    from sb3_pearl.common.evaluation import success_key
    from sb3_pearl.pearl.evaluation import evaluate_meta_estimates

    scores = evaluate_meta_estimates(
        trained_model, success_envs(first, 2), trained_model.test_tasks, ["product", "mean"], 20, 2, seed=0
    )
    if expected is None:  # an env that never reports success scores none
        assert set(scores) == {"product", "mean"}
        return
    for estimate in ("product", "mean"):
        successes, lengths = scores[success_key(estimate)]
        assert successes.shape == (5, 2) and (successes == expected).all()
        np.testing.assert_array_equal(lengths, scores[estimate][1])
    # The same returns as without success reports: success is only read from info.
    plain = evaluate_meta_estimates(
        trained_model, success_envs(None, 2), trained_model.test_tasks, ["product", "mean"], 20, 2, seed=0
    )
    np.testing.assert_array_equal(scores["product"][0], plain["product"][0])


@pytest.mark.parametrize(("first", "expected"), [(5, 1.0), (EPISODE + 1, 0.0)])
def test_an_sb3_policys_meta_test_scores_success_too(first, expected):
    from stable_baselines3 import SAC

    from sb3_pearl.common.evaluation import score_on_tasks, success_key

    tasks = gym.make(POINT).unwrapped.sample_tasks(3, 0)
    model = SAC("MlpPolicy", gym.make(POINT), learning_starts=10, seed=0)
    scores = score_on_tasks(model, success_envs(first, 1), tasks, n_eval_episodes=2, seed=0)
    successes, _ = scores[success_key(POLICY)]
    assert successes.shape == (3, 2) and (successes == expected).all()
    assert success_key(POLICY) not in score_on_tasks(model, success_envs(None, 1), tasks, seed=0)


def test_the_meta_test_callback_writes_and_resumes_the_successes(point_env, tmp_path):
    from sb3_pearl.common.callbacks import EvaluationLog

    model = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs())
    callback = MetaEvalCallback(
        success_envs(5, 2), eval_freq=1, n_explore_steps=20, log_path=str(tmp_path), extra_posteriors=["mean"]
    )
    model.learn(total_timesteps=300, callback=callback)
    data = np.load(tmp_path / "evaluations.npz")
    assert data["task_successes"].shape == data["task_successes_mean"].shape == data["task_returns"].shape
    assert (data["task_successes"] == 1.0).all()
    log = EvaluationLog()
    assert log.continue_from(str(tmp_path / "evaluations.npz"), max_timesteps=240) == 1
    assert set(log.successes) == {"", "mean"} and len(log.successes[""]) == 1


def test_maml_ppos_meta_test_scores_success_too(maml_model, tmp_path):
    evaluation = MAMLEvalCallback(success_envs(5, 1), eval_freq=1, n_explore_steps=30, log_path=str(tmp_path))
    maml_model.learn(total_timesteps=1, callback=evaluation)
    with np.load(tmp_path / "evaluations.npz") as data:
        assert (data["task_successes"] == 1.0).all() and data["task_successes"].shape == data["task_returns"].shape

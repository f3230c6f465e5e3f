"""MAML-PPO: MAML (Finn et al. 2017) with a PPO clipped outer objective, as a Stable-Baselines3 algorithm.

One meta-iteration, for a meta-batch of training tasks i:

1. collect ``n_inner_episodes`` episodes with the meta-parameters theta;
2. inner step: fit a linear baseline to the task's returns, advantages A_i with GAE, and
   ``theta'_i = theta - inner_lr * grad_theta L_i(theta)`` with the vanilla policy gradient loss
   ``L_i = -mean(log pi_theta(a|s) A_i)``; the step is functional (``torch.func.functional_call``), batched
   over tasks with ``torch.func.vmap``, so theta itself is never modified;
3. collect ``n_outer_episodes`` episodes with theta'_i;
4. outer step: Adam on the PPO clipped surrogate of the post-update data, with the ratio
   ``pi_{theta'_i(theta)}(a|s) / pi_{theta'_i,old}(a|s)``; theta'_i(theta) is recomputed from the stored
   pre-update data in every epoch, so the outer gradient flows through the inner step (second order, or
   first order with ``first_order=True``).

Meta-test (:meth:`MAMLPPO.adapt`; :func:`sb3_pearl.maml_ppo.evaluation.evaluate_maml` on a task set): the
inner step on ``n_steps`` steps of the new task, then act with theta'. The episode batch is in
:mod:`sb3_pearl.maml_ppo.episodes`.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import check_for_correct_spaces
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from torch import nn
from torch.func import functional_call, grad, vmap

from sb3_pearl.common.callbacks import iteration_callbacks
from sb3_pearl.common.guards import POLICY_GRADIENT_CAUSES, LossWatch
from sb3_pearl.common.tasks import check_task_protocol, sample_task_sets
from sb3_pearl.common.validation import (
    MAML_PPO_RULES,
    SIZE,
    check_arguments,
    check_box_spaces,
    check_policy_choice,
    check_value,
)
from sb3_pearl.maml_ppo.baselines import discounted_returns, fit_linear_baseline, generalized_advantages
from sb3_pearl.maml_ppo.episodes import EpisodeBatch, stack_episodes

SelfMAMLPPO = TypeVar("SelfMAMLPPO", bound="MAMLPPO")

# The policy is a child of _ParameterSwap, so its parameters are addressed as "policy.<name>" there.
PREFIX = "policy."
# Parameters of the (unused) value head; all the others shape the action distribution and are meta-learned.
VALUE_PARAMETER_PREFIXES = ("value_net.", "mlp_extractor.value_net.", "vf_features_extractor.")
LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)
ADVANTAGE_EPS = 1e-8

Parameters = dict[str, th.Tensor]


class _ParameterSwap(nn.Module):
    """Runs a function while the policy's parameters are replaced: ``functional_call(swap, params, (f, ...))``.

    ``torch.func.functional_call`` only calls a module's ``forward``; this module's forward calls any function,
    so that the policy's own methods (its forward pieces, ``predict``) run with adapted parameters.
    """

    def __init__(self, policy: ActorCriticPolicy):
        super().__init__()
        self.policy = policy

    def forward(self, function: Any, *args: Any) -> Any:
        return function(*args)


def gaussian_log_prob(actions: th.Tensor, mean: th.Tensor, log_std: th.Tensor) -> th.Tensor:
    """Log-density of ``actions`` under the diagonal Gaussian ``N(mean, exp(log_std)^2)``, summed over action dims."""
    return (-0.5 * ((actions - mean) / log_std.exp()) ** 2 - log_std - LOG_SQRT_2PI).sum(dim=-1)


class MAMLPPO(BaseAlgorithm):
    """MAML with a vanilla policy-gradient inner step and a PPO clipped outer objective (MAML-PPO).

    Each meta-iteration draws ``meta_batch_size`` training tasks without replacement; per task it collects
    ``n_inner_episodes`` episodes with the meta-parameters theta, fits a linear feature baseline (features
    ``o, o^2, t/100, (t/100)^2, (t/100)^3, 1``, as the original MAML) by regularised least squares on that
    task's own data, takes ``n_inner_steps`` functional gradient steps of size ``inner_lr`` on the loss
    ``-mean(log pi(a|s) A)`` (GAE advantages, normalised per task) and collects ``n_outer_episodes`` episodes
    with the adapted parameters. The outer loss is PPO's clipped surrogate on the post-update data
    (advantages from a baseline fitted to it, normalised per task), averaged over tasks; Adam minimises it
    for ``n_outer_epochs`` full-batch epochs, each recomputing the adapted parameters from the stored
    pre-update data so that the gradient flows through the inner step. Episodes are the unit of collection
    (they reset as they end, and a return ends with its episode). ``num_timesteps`` counts every training
    step, pre- and post-update.

    The policy is SB3's ``ActorCriticPolicy`` with a diagonal Gaussian (state-independent ``log_std``); the
    inner step adapts every parameter of the action distribution (``log_std`` included); the value head is
    unused, the linear baseline replaces it.

    :param policy: ``"MlpPolicy"`` or an ``ActorCriticPolicy`` subclass with a diagonal Gaussian.
    :param env: an env (or env id) whose unwrapped env has the task protocol; one env only.
    :param learning_rate: Adam's learning rate for the outer step (or a schedule); default 1e-3.
    :param meta_batch_size: tasks per meta-iteration, drawn without replacement; default 20.
    :param n_inner_episodes: pre-update episodes per task (the inner step's data); default 10.
    :param n_outer_episodes: post-update episodes per task (the outer step's data); default None: as many as
        ``n_inner_episodes``.
    :param inner_lr: step size of the inner gradient step; default 0.1.
    :param n_inner_steps: inner gradient steps, all on the same pre-update data; default 1.
    :param n_outer_epochs: full-batch Adam steps on the outer loss per meta-iteration; default 5.
    :param clip_range: PPO's clipping of the probability ratio, in (0, 1]; default 0.5.
    :param gamma: discount factor; default 0.99.
    :param gae_lambda: GAE's lambda; default 1.0 (discounted return minus the baseline, as MAML).
    :param first_order: if True, the inner gradient is detached (first-order MAML); default False (second order).
    :param baseline_reg_coeff: ridge coefficient of the linear baseline's least squares; default 1e-5.
    :param n_train_tasks: number of meta-training tasks; default 100.
    :param n_test_tasks: number of held-out meta-test tasks; default 20.
    :param task_seed: seed from which the training and the test task sets are derived (as PEARL); default 0.
    :param policy_kwargs: arguments of the policy (``net_arch``, ``activation_fn``, ``log_std_init``, ...).
    :param tensorboard_log: TensorBoard log folder (None: no TensorBoard).
    :param verbose: 0 silent, 1 info, 2 debug.
    :param seed: seed of the random generators.
    :param device: ``"cpu"``, ``"cuda"`` or ``"auto"``.
    :param _init_setup_model: build the networks at construction.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": ActorCriticPolicy}
    policy: ActorCriticPolicy

    def __init__(
        self,
        policy: str | type[ActorCriticPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 1e-3,
        meta_batch_size: int = 20,
        n_inner_episodes: int = 10,
        n_outer_episodes: int | None = None,
        inner_lr: float = 0.1,
        n_inner_steps: int = 1,
        n_outer_epochs: int = 5,
        clip_range: float = 0.5,
        gamma: float = 0.99,
        gae_lambda: float = 1.0,
        first_order: bool = False,
        baseline_reg_coeff: float = 1e-5,
        n_train_tasks: int = 100,
        n_test_tasks: int = 20,
        task_seed: int = 0,
        policy_kwargs: dict[str, Any] | None = None,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        check_policy_choice(policy, self.policy_aliases, ActorCriticPolicy, error=ValueError)
        if n_outer_episodes is None:
            n_outer_episodes = n_inner_episodes
        arguments = dict(locals())
        check_arguments(
            {name: arguments[name] for name in MAML_PPO_RULES if name in arguments}, MAML_PPO_RULES, source="MAMLPPO"
        )
        if meta_batch_size > n_train_tasks:
            raise ValueError(
                f"meta_batch_size ({meta_batch_size}) exceeds n_train_tasks ({n_train_tasks}): the meta-batch's "
                "tasks are drawn without replacement, so use meta_batch_size <= n_train_tasks."
            )
        super().__init__(
            policy,
            env,
            learning_rate,
            policy_kwargs=policy_kwargs,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=False,
            seed=seed,
        )
        if self.env is not None:
            check_box_spaces(
                "MAMLPPO", self.observation_space, self.action_space, ValueError, " (the linear baseline's features)"
            )
            check_task_protocol(self.env)
        self.meta_batch_size = int(meta_batch_size)
        self.n_inner_episodes = int(n_inner_episodes)
        self.n_outer_episodes = int(n_outer_episodes)
        self.inner_lr = float(inner_lr)
        self.n_inner_steps = int(n_inner_steps)
        self.n_outer_epochs = int(n_outer_epochs)
        self.clip_range = float(clip_range)
        self.gamma = float(gamma)
        self.gae_lambda = float(gae_lambda)
        self.first_order = bool(first_order)
        self.baseline_reg_coeff = float(baseline_reg_coeff)
        self.n_train_tasks = int(n_train_tasks)
        self.n_test_tasks = int(n_test_tasks)
        self.task_seed = task_seed
        self.n_iterations = 0
        self.train_tasks: list = []
        self.test_tasks: list = []
        self._adapted_parameters: Parameters | None = None
        if _init_setup_model:
            assert self.env is not None, "MAMLPPO needs an environment to draw its tasks from."
            self.train_tasks, self.test_tasks = sample_task_sets(self.env, n_train_tasks, n_test_tasks, task_seed)
            self._setup_model()

    # -- construction -----------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        if self.policy_kwargs.get("use_sde", False):
            raise ValueError("MAMLPPO needs a diagonal Gaussian policy: use_sde=True is not supported.")
        self.policy = self.policy_class(  # type: ignore[assignment]
            self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs
        )
        self.policy = self.policy.to(self.device)
        if not isinstance(self.policy.action_dist, DiagGaussianDistribution):
            raise ValueError(
                f"MAMLPPO needs a diagonal Gaussian action distribution, the policy has "
                f"{type(self.policy.action_dist).__name__}."
            )
        self._parameter_swap = _ParameterSwap(self.policy)
        self._meta_parameter_names = [
            name for name, _ in self.policy.named_parameters() if not name.startswith(VALUE_PARAMETER_PREFIXES)
        ]
        self._adapted_parameters = None

    # -- the policy as a function of its parameters -----------------------------------------------------
    def _meta_parameters(self) -> Parameters:
        """theta: the parameters of the action distribution, keyed for :class:`_ParameterSwap`."""
        named = dict(self.policy.named_parameters())
        return {PREFIX + name: named[name] for name in self._meta_parameter_names}

    def _mean_and_log_std(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """The Gaussian's mean and log-std under the policy's current (possibly swapped) parameters."""
        features = self.policy.pi_features_extractor(
            preprocess_obs(obs, self.observation_space, normalize_images=self.policy.normalize_images)
        )
        mean = self.policy.action_net(self.policy.mlp_extractor.forward_actor(features))
        return mean, self.policy.log_std

    def _distribution(self, parameters: Parameters | None, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        if parameters is None:
            return self._mean_and_log_std(obs)
        return functional_call(self._parameter_swap, parameters, (self._mean_and_log_std, obs))

    def _log_prob(self, parameters: Parameters, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        mean, log_std = self._distribution(parameters, obs)
        return gaussian_log_prob(actions, mean, log_std)

    def _inner_loss(
        self, parameters: Parameters, obs: th.Tensor, actions: th.Tensor, advantages: th.Tensor, mask: th.Tensor
    ) -> th.Tensor:
        """One task's vanilla policy-gradient loss ``-mean(log pi(a|s) A)`` over its real steps."""
        log_prob = self._log_prob(parameters, obs, actions)
        return -(log_prob * advantages * mask).sum() / mask.sum()

    # -- advantages and the inner step ------------------------------------------------------------------
    def _advantages(self, batch: EpisodeBatch) -> th.Tensor:
        """Per-task normalised GAE advantages against a linear baseline fitted to the task's own data."""
        flat_obs = batch.observations.flatten(3)
        returns = discounted_returns(batch.rewards, batch.mask, self.gamma)
        values = fit_linear_baseline(flat_obs, returns, batch.mask, self.baseline_reg_coeff)
        advantages = generalized_advantages(batch.rewards, values, batch.mask, self.gamma, self.gae_lambda)
        count = batch.mask.sum(dim=(1, 2), keepdim=True)
        mean = advantages.sum(dim=(1, 2), keepdim=True) / count
        variance = (((advantages - mean) * batch.mask) ** 2).sum(dim=(1, 2), keepdim=True) / count
        return (advantages - mean) / (variance.sqrt() + ADVANTAGE_EPS) * batch.mask

    def _inner_update(
        self, parameters: Parameters, batch: EpisodeBatch, advantages: th.Tensor, create_graph: bool
    ) -> Parameters:
        """theta'_i for every task of ``batch``: ``n_inner_steps`` steps ``theta - inner_lr * grad L_i``.

        Batched over tasks (``vmap`` of ``grad``); the result has a leading task axis. With ``create_graph``
        the inner gradient stays in the autograd graph of ``parameters`` (second order); without, it is
        detached (first order: theta' still depends on theta through the identity term).
        """
        obs, actions = batch.flat(batch.observations), batch.flat(batch.actions)
        flat_advantages, mask = batch.flat(advantages), batch.flat(batch.mask)
        adapted, parameter_axis = parameters, None
        for _ in range(self.n_inner_steps):
            gradients = vmap(grad(self._inner_loss), in_dims=(parameter_axis, 0, 0, 0, 0))(
                adapted, obs, actions, flat_advantages, mask
            )
            if not create_graph:
                gradients = {name: gradient.detach() for name, gradient in gradients.items()}
            adapted = {name: adapted[name] - self.inner_lr * gradients[name] for name in adapted}
            parameter_axis = 0
        return adapted

    # -- data collection --------------------------------------------------------------------------------
    def _rollout(
        self,
        env: VecEnv,
        parameters: Parameters | None,
        n_episodes: int | None = None,
        n_steps: int | None = None,
        callback: BaseCallback | None = None,
    ) -> list[dict[str, np.ndarray]] | None:
        """Reset ``env`` and act with ``parameters`` (None: theta) for ``n_episodes`` whole episodes or for
        ``n_steps`` steps (the last episode may be cut). With a ``callback`` (training) every step counts in
        ``num_timesteps`` and calls ``callback.on_step()``; returns None if the callback asked to stop."""
        assert isinstance(self.action_space, spaces.Box)
        low, high = self.action_space.low, self.action_space.high
        episodes: list[dict[str, np.ndarray]] = []
        current: dict[str, list] = {key: [] for key in ("observations", "actions", "rewards", "log_probs")}
        obs = env.reset()
        n_taken = 0
        while True:
            with th.no_grad():
                mean, log_std = self._distribution(parameters, th.as_tensor(obs, device=self.device))
                action = mean + log_std.exp() * th.randn_like(mean)
                log_prob = gaussian_log_prob(action, mean, log_std)
            action_array = action.cpu().numpy()
            # As SB3's PPO: the env gets the clipped action, the log-probability is of the sampled one.
            new_obs, rewards, dones, infos = env.step(np.clip(action_array, low, high))
            n_taken += 1
            for key, value in (
                ("observations", obs[0]),
                ("actions", action_array[0]),
                ("rewards", float(rewards[0])),
                ("log_probs", float(log_prob[0])),
            ):
                current[key].append(value)
            if callback is not None:
                self.num_timesteps += 1
                callback.update_locals(locals())
                if not callback.on_step():
                    return None
            obs = new_obs
            cut = n_steps is not None and n_taken == n_steps
            if dones[0] or cut:
                episodes.append({key: np.asarray(values, dtype=np.float32) for key, values in current.items()})
                current = {key: [] for key in current}
                if callback is not None and dones[0]:
                    self._episode_num += 1
            if cut or (n_episodes is not None and len(episodes) == n_episodes):
                return episodes

    def _collect(
        self, callback: BaseCallback, task_indices: np.ndarray, adapted: Parameters | None
    ) -> EpisodeBatch | None:
        """Episodes on each training task of ``task_indices``: with theta (``adapted`` None) or with task i's
        theta'_i (``adapted`` has a leading task axis). Returns None if a callback asked to stop."""
        assert self.env is not None
        n_episodes = self.n_inner_episodes if adapted is None else self.n_outer_episodes
        tasks_episodes = []
        for position, task_index in enumerate(task_indices):
            self.env.env_method("set_task", self.train_tasks[task_index])
            parameters = None if adapted is None else {name: value[position] for name, value in adapted.items()}
            episodes = self._rollout(self.env, parameters, n_episodes=n_episodes, callback=callback)
            if episodes is None:
                return None
            tasks_episodes.append(episodes)
        return stack_episodes(tasks_episodes, self.device)

    # -- meta-training ----------------------------------------------------------------------------------
    def learn(
        self: SelfMAMLPPO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "MAMLPPO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMAMLPPO:
        """Meta-train until ``total_timesteps`` environment steps (pre- and post-update) have been collected.

        Each meta-iteration is finished whole, so training may overshoot ``total_timesteps`` by up to one
        iteration (``meta_batch_size * (n_inner_episodes + n_outer_episodes)`` episodes). Callbacks get
        ``on_step`` at every environment step, ``on_rollout_start``/``on_rollout_end`` around each
        iteration's collection, and :class:`~sb3_pearl.common.callbacks.IterationCallback` children their
        ``on_iteration_end`` (after the outer update) and ``on_iteration_logged``. ``log_interval`` counts
        meta-iterations.
        """
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        assert self.env is not None, "Set an environment (model.set_env) before calling learn()."
        keep_going = True
        while keep_going and self.num_timesteps < total_timesteps:
            keep_going = self._meta_iteration(callback)
            if not keep_going:
                break
            self.n_iterations += 1
            for iteration_callback in iteration_callbacks(callback):
                keep_going = iteration_callback.on_iteration_end() and keep_going
            if log_interval > 0 and self.n_iterations % log_interval == 0:
                self.dump_logs()
            for iteration_callback in iteration_callbacks(callback):
                iteration_callback.on_iteration_logged()
        callback.on_training_end()
        return self

    def _meta_iteration(self, callback: BaseCallback) -> bool:
        """Collect pre- and post-update episodes on a meta-batch, then the outer update; False: stopped."""
        task_indices = np.random.choice(self.n_train_tasks, self.meta_batch_size, replace=False)
        self.policy.set_training_mode(False)
        callback.on_rollout_start()
        pre_update = self._collect(callback, task_indices, adapted=None)
        if pre_update is None:
            return False
        pre_advantages = self._advantages(pre_update)
        theta = {name: parameter.detach() for name, parameter in self._meta_parameters().items()}
        adapted = self._inner_update(theta, pre_update, pre_advantages, create_graph=False)
        post_update = self._collect(callback, task_indices, adapted=adapted)
        if post_update is None:
            return False
        callback.on_rollout_end()
        self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
        self.train(pre_update, pre_advantages, post_update)
        self.logger.record("rollout/pre_update_return", pre_update.episode_returns().mean().item())
        self.logger.record("rollout/post_update_return", post_update.episode_returns().mean().item())
        self.logger.record("rollout/ep_len_mean", post_update.episode_lengths().mean().item())
        return True

    def train(self, pre_update: EpisodeBatch, pre_advantages: th.Tensor, post_update: EpisodeBatch) -> None:
        """The outer update: ``n_outer_epochs`` Adam steps on the PPO clipped surrogate of the post-update data.

        Every epoch recomputes theta'_i(theta) from the pre-update data, so the gradient reaches theta through
        the inner step; the ratio's denominator is the probability under theta'_i at collection time.
        A non-finite inner or outer loss raises :class:`~sb3_pearl.common.guards.NonFiniteError` after the
        epochs, before anything is logged or saved.
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        theta = self._meta_parameters()
        with th.no_grad():
            inner_losses = vmap(self._inner_loss, in_dims=(None, 0, 0, 0, 0))(
                theta,
                pre_update.flat(pre_update.observations),
                pre_update.flat(pre_update.actions),
                pre_update.flat(pre_advantages),
                pre_update.flat(pre_update.mask),
            )
        post_advantages = self._advantages(post_update)
        mask = post_update.flat(post_update.mask)
        outer_losses, clip_fractions = [], []
        approx_kl = th.zeros(())
        watch = LossWatch(("inner loss", "outer loss"), self.device, POLICY_GRADIENT_CAUSES)
        first_update = self._n_updates
        for epoch in range(self.n_outer_epochs):
            loss, log_ratio = self._outer_loss(theta, pre_update, pre_advantages, post_update, post_advantages)
            watch.update(epoch, (inner_losses.mean(), loss))
            self.policy.optimizer.zero_grad()
            loss.backward()
            self.policy.optimizer.step()
            self._n_updates += 1
            with th.no_grad():
                ratio = log_ratio.exp()
                outer_losses.append(loss.item())
                clipped_steps = ((ratio - 1).abs() > self.clip_range).float()
                clip_fractions.append(((clipped_steps * mask).sum() / mask.sum()).item())
                # KL(old || new) with the low-variance estimator (r - 1) - log r, as SB3's PPO.
                approx_kl = (((ratio - 1) - log_ratio) * mask).sum() / mask.sum()
        watch.check(first_update, self.num_timesteps)

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/inner_loss", inner_losses.mean().item())
        self.logger.record("train/outer_loss", float(np.mean(outer_losses)))
        self.logger.record("train/clip_fraction", float(np.mean(clip_fractions)))
        self.logger.record("train/approx_kl", approx_kl.item())
        self.logger.record("train/std", self.policy.log_std.detach().exp().mean().item())

    def _outer_loss(
        self,
        theta: Parameters,
        pre_update: EpisodeBatch,
        pre_advantages: th.Tensor,
        post_update: EpisodeBatch,
        post_advantages: th.Tensor,
    ) -> tuple[th.Tensor, th.Tensor]:
        """PPO's clipped surrogate loss at theta'_i(theta), averaged over each task's steps, then over tasks.

        :return: the loss and the log-ratios ``log pi_{theta'_i(theta)} - log pi_old``, ``[tasks, steps]``.
        """
        adapted = self._inner_update(theta, pre_update, pre_advantages, create_graph=not self.first_order)
        obs, actions = post_update.flat(post_update.observations), post_update.flat(post_update.actions)
        mask, advantages = post_update.flat(post_update.mask), post_update.flat(post_advantages)
        log_ratio = vmap(self._log_prob)(adapted, obs, actions) - post_update.flat(post_update.log_probs)
        ratio = log_ratio.exp()
        clipped = ratio.clamp(1 - self.clip_range, 1 + self.clip_range)
        surrogate = th.minimum(ratio * advantages, clipped * advantages)
        loss = -((surrogate * mask).sum(dim=1) / mask.sum(dim=1)).mean()
        return loss, log_ratio

    def dump_logs(self) -> None:
        """Write the log row of the last meta-iteration (time, iterations, training and rollout statistics)."""
        time_elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        self.logger.record("time/iterations", self.n_iterations, exclude="tensorboard")
        self.logger.record("time/fps", int((self.num_timesteps - self._num_timesteps_at_start) / time_elapsed))
        self.logger.record("time/time_elapsed", int(time_elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(step=self.num_timesteps)

    # -- meta-test --------------------------------------------------------------------------------------
    def adapt(self, env: gym.Env | VecEnv, n_steps: int = 200, seed: int | None = None) -> dict[str, th.Tensor]:
        """Adapt to the env's current task: ``n_steps`` steps with theta, then the inner step(s).

        The env is reset and explored with theta (episodes reset as they end; the last one may be cut), a
        linear baseline is fitted to those steps and ``n_inner_steps`` inner steps give theta'. Afterwards
        :meth:`predict` acts with theta' until :meth:`reset_adaptation` or the next ``adapt``. These steps
        do not count in ``num_timesteps``.

        :param env: the env whose current task (``set_task``) is explored; it is reset first.
        :param n_steps: exploration steps.
        :param seed: if given, seeds the env reset and the exploration noise (without changing the global
            random state), so that adaptation is reproducible.
        :return: theta', keyed by the policy's parameter names.
        """
        check_value("n_steps", n_steps, SIZE)
        vec_env = env if isinstance(env, VecEnv) else DummyVecEnv([lambda: env])
        if vec_env.num_envs != 1:
            raise ValueError(f"adapt() explores one env, got a VecEnv of {vec_env.num_envs}.")
        check_for_correct_spaces(vec_env, self.observation_space, self.action_space)
        self.policy.set_training_mode(False)
        theta = {name: parameter.detach() for name, parameter in self._meta_parameters().items()}
        devices = [self.device] if self.device.type == "cuda" else []
        with th.random.fork_rng(devices=devices, enabled=seed is not None):
            if seed is not None:
                th.manual_seed(seed)
                vec_env.seed(seed)
            episodes = self._rollout(vec_env, None, n_steps=int(n_steps))
        assert episodes is not None
        batch = stack_episodes([episodes], self.device)
        adapted = self._inner_update(theta, batch, self._advantages(batch), create_graph=False)
        self._adapted_parameters = {name: value[0].detach() for name, value in adapted.items()}
        return self.adapted_parameters  # type: ignore[return-value]

    @property
    def adapted_parameters(self) -> dict[str, th.Tensor] | None:
        """theta' of the last :meth:`adapt`, keyed by the policy's parameter names (None: not adapted)."""
        if self._adapted_parameters is None:
            return None
        return {name[len(PREFIX) :]: value for name, value in self._adapted_parameters.items()}

    def reset_adaptation(self) -> None:
        """Act with the meta-parameters theta again (forget the last :meth:`adapt`)."""
        self._adapted_parameters = None

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's ``predict``, with the adapted parameters theta' after :meth:`adapt` (theta otherwise)."""
        if self._adapted_parameters is None:
            return self.policy.predict(observation, state, episode_start, deterministic)
        return functional_call(
            self._parameter_swap,
            self._adapted_parameters,
            (self.policy.predict, observation, state, episode_start, deterministic),
        )

    # -- saving -----------------------------------------------------------------------------------------
    def _excluded_save_params(self) -> list[str]:
        # theta' is transient: a saved model holds theta; the swap module holds the policy.
        return [*super()._excluded_save_params(), "_parameter_swap", "_adapted_parameters", "_meta_parameter_names"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []

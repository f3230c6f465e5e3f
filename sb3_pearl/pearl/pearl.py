"""PEARL (Rakelly et al. 2019) and RBF-PEARL as a Stable-Baselines3 off-policy algorithm."""

from __future__ import annotations

import inspect
import io
import pathlib
import zipfile
from collections import deque
from collections.abc import Sequence
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback, ProgressBarCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import load_from_pkl
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import check_for_correct_spaces, polyak_update
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from torch.nn import functional as F

from sb3_pearl.common.callbacks import PhaseClock, iteration_callbacks
from sb3_pearl.common.guards import LossWatch, check_finite_transitions
from sb3_pearl.common.safe_storage import (
    NotPlainData,
    box_from_plain,
    box_to_plain,
    from_plain,
    kwargs_from_plain,
    kwargs_to_plain,
    pickled_entries,
    to_plain,
)
from sb3_pearl.common.tasks import check_task_protocol, sample_task_sets
from sb3_pearl.common.validation import PEARL_RULES, check_arguments, check_box_spaces, check_policy_choice
from sb3_pearl.pearl.buffers import MultiTaskReplayBuffer
from sb3_pearl.pearl.encoder import ContextEncoder, kl_to_standard_normal, product_of_gaussians
from sb3_pearl.pearl.estimates import DEFAULT_POSTERIOR, POSTERIOR_ESTIMATES, check_posterior_estimates
from sb3_pearl.pearl.policies import ContextActor, ContextCritic, ContextPolicy, RBFContextPolicy
from sb3_pearl.pearl.precision import choose_precision

SelfPEARL = TypeVar("SelfPEARL", bound="PEARL")
# Constructor arguments fixed by what a saved model holds: the networks' shapes and the task sets.
NETWORK_SHAPING_ARGUMENTS = (
    "policy",
    "policy_kwargs",
    "latent_dim",
    "use_next_obs_in_context",
    "n_train_tasks",
    "n_test_tasks",
    "task_seed",
)
DEFAULT_REWARD_DECODER_NET_ARCH = (64, 64)
# The arguments whose allowed values depend on one another (check_argument_combination).
COMBINED_ARGUMENTS = (
    "meta_batch_size",
    "n_train_tasks",
    "n_initial_steps",
    "n_tasks_per_iteration",
    "n_prior_steps",
    "n_posterior_steps",
    "n_extra_posterior_steps",
    "freeze_encoder",
    "reward_decoder_coef",
)


def check_argument_combination(values: dict[str, Any]) -> None:
    """Refuse PEARL arguments that are valid one by one but not together (``values``: COMBINED_ARGUMENTS).

    The constructor calls it, and so does :meth:`PEARL.load` on the saved settings with its keyword arguments
    applied, since SB3's loading sets those as attributes past the constructor.
    """
    if values["meta_batch_size"] > values["n_train_tasks"]:
        raise ValueError(
            f"meta_batch_size ({values['meta_batch_size']}) exceeds n_train_tasks ({values['n_train_tasks']}): the "
            "meta-batch's tasks are drawn without replacement, so use meta_batch_size <= n_train_tasks."
        )
    if values["n_initial_steps"] == 0:
        raise ValueError("n_initial_steps must be >= 1: every training task needs data before the first update.")
    collected = values["n_prior_steps"] + values["n_posterior_steps"] + values["n_extra_posterior_steps"]
    if values["n_tasks_per_iteration"] * collected == 0:
        raise ValueError(
            "An iteration would collect no environment steps (n_tasks_per_iteration times the sum of "
            "n_prior_steps, n_posterior_steps and n_extra_posterior_steps is 0), so learn() could never end."
        )
    if values["n_prior_steps"] + values["n_posterior_steps"] == 0:
        raise ValueError(
            "n_prior_steps and n_posterior_steps are both 0: every iteration empties the drawn tasks' encoder "
            "context and collects none, so the next gradient step has no context to infer z from. Give one of "
            "them >= 1 (the defaults: n_prior_steps=400, n_posterior_steps=0)."
        )
    if values["freeze_encoder"] and values["reward_decoder_coef"] > 0:
        raise ValueError(
            f"freeze_encoder=True with reward_decoder_coef={values['reward_decoder_coef']}: the reward decoder "
            "trains with the encoder's optimizer, which a frozen encoder never steps, and its loss cannot reach "
            "z either; set reward_decoder_coef=0 or train the encoder."
        )


class PEARL(OffPolicyAlgorithm):
    """Probabilistic Embeddings for Actor-critic RL, with optional RBF lifting of the task variable.

    Meta-training: every training task first collects ``n_initial_steps`` with z drawn from the prior;
    then each iteration draws ``n_tasks_per_iteration`` tasks, each of which collects ``n_prior_steps``
    with z from the prior and ``n_posterior_steps`` with z from the posterior (both also fill the task's
    encoder buffer, which keeps only this round) and ``n_extra_posterior_steps`` with z from the posterior
    (RL buffer only); then ``gradient_steps`` updates on meta-batches of tasks follow. Each update infers
    q(z | c) from ``context_batch_size`` recent transitions per task, samples z with the
    reparameterisation trick and trains a task-conditioned SAC: the critic loss and ``kl_lambda`` times
    the KL to N(0, I) train the encoder, the actor sees a detached z. Defaults follow the original PEARL
    code. z is resampled at the start of every collected episode.

    :param policy: ``"ContextPolicy"`` (identity transform: vanilla PEARL; ``policy_kwargs`` selects
        ``latent_transform="mlp"`` for the parameter-matched PEARL) or ``"RBFContextPolicy"`` (RBF-PEARL;
        ``rbf_trainable=False`` gives RBF-PEARL-fp), or a :class:`ContextPolicy` subclass.
    :param env: an env (or env id) whose unwrapped env has the task protocol; one env only.
    :param latent_dim: size of the task variable z.
    :param meta_batch_size: tasks per gradient step, drawn without replacement from the training tasks.
    :param batch_size: RL transitions per task and gradient step.
    :param context_batch_size: context transitions per task and gradient step.
    :param kl_lambda: weight of the KL term (summed over latent dimensions, then reduced over the
        meta-batch's tasks by ``kl_reduction``).
    :param kl_reduction: ``"sum"`` over the meta-batch's tasks (the original code's; the term then grows
        with ``meta_batch_size``) or ``"mean"`` over them.
    :param learning_rate: learning rate of actor, critics, encoder and entropy coefficient (or schedule).
    :param buffer_size: replay capacity per task, in slots (one per transition plus one per episode end).
    :param tau: soft target update coefficient.
    :param gamma: discount factor.
    :param n_train_tasks: number of meta-training tasks.
    :param n_test_tasks: number of held-out meta-test tasks.
    :param task_seed: seed from which the training and the test task sets are derived (different seeds).
    :param n_initial_steps: steps per training task collected before training, z from the prior.
    :param n_tasks_per_iteration: tasks that collect data in each iteration (drawn with replacement).
    :param n_prior_steps: steps per drawn task and iteration with z from the prior (RL and encoder data).
    :param n_posterior_steps: steps with z from the posterior (RL and encoder data).
    :param n_extra_posterior_steps: steps with z from the posterior (RL data only).
    :param gradient_steps: gradient steps per iteration.
    :param ent_coef: entropy coefficient, ``"auto"`` (learned, initial 1) or ``"auto_<init>"`` or a float.
    :param target_update_interval: gradient steps between target network updates.
    :param target_entropy: target entropy of the learned coefficient (``"auto"``: -dim(A)).
    :param reward_scale: factor on rewards in the critic targets (the context sees raw rewards).
    :param use_next_obs_in_context: include s' in context transitions.
    :param normalize_context_rewards: divide the reward feature of every context transition the encoder
        sees (training, collection and meta-test) by the standard deviation of the rewards collected so
        far (updated before each iteration's gradient steps; saved with the model as
        ``context_reward_scale``), so that tasks whose rewards range over thousands do not dominate the
        encoder's input. Default False (the paper's raw rewards).
    :param precision: ``"auto"`` (default), ``"fp32"`` or ``"bf16"``. With bf16 the networks' forward passes
        in the gradient steps run under ``torch.autocast`` with bfloat16 (AVX-512 BF16 or AMX on CPUs,
        tensor cores on CUDA); weights, optimizer state, log-probabilities, the tanh correction, the KL,
        losses and targets stay in fp32. Acting (collection, ``adapt``, ``predict``) is always fp32.
        ``"auto"`` takes bf16 only where it is faster for this model's critic shapes
        (:mod:`sb3_pearl.pearl.precision`: fp32 on CPUs without bf16 units, where autocast emulates bf16 at
        about three times the cost); after construction ``precision`` holds the resolved value (saved with
        the model; pass ``precision="auto"`` to :meth:`load` to decide again on another machine) and
        ``precision_reason`` says why.
    :param freeze_encoder: if True, the context encoder is not trained (no gradient reaches it): fresh actor
        and critics learn on a fixed task representation, e.g. one copied from another run with
        :meth:`load_encoder` (the paper's encoder analysis), which it reads at the reward scale it was
        loaded with; ``reward_decoder_coef`` must then be 0. Default False.
    :param reward_decoder_coef: weight of an auxiliary loss that is not in PEARL or the paper (default 0:
        off): a reward decoder predicts each RL-batch transition's reward from (s, a[, s']) and the
        task's reparameterised z, and its mean squared error (rewards times ``context_reward_scale``)
        joins the critic loss and the KL in training the encoder, as VariBAD trains its encoder, so
        that z must carry the reward function rather than only what helps the critics on the training
        tasks. Its network is ``policy_kwargs["reward_decoder_net_arch"]`` (default [64, 64]).
    :param policy_kwargs: policy arguments: ``latent_transform``, ``n_rbf``, ``rbf_trainable``,
        ``rbf_range``, ``net_arch``, ``encoder_net_arch``, ``activation_fn``, ``n_critics``, ...
    :param stats_window_size: episodes averaged in the rollout logs.
    :param tensorboard_log: TensorBoard log folder (None: no TensorBoard).
    :param verbose: 0 silent, 1 info, 2 debug.
    :param seed: seed of the random generators.
    :param device: ``"cpu"``, ``"cuda"`` or ``"auto"``.
    :param _init_setup_model: build the networks at construction.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "ContextPolicy": ContextPolicy,
        "RBFContextPolicy": RBFContextPolicy,
    }
    policy: ContextPolicy
    replay_buffer: MultiTaskReplayBuffer  # type: ignore[assignment]
    actor: ContextActor
    critic: ContextCritic
    critic_target: ContextCritic
    encoder: ContextEncoder

    def __init__(
        self,
        policy: str | type[ContextPolicy],
        env: GymEnv | str | None,
        latent_dim: int = 5,
        meta_batch_size: int = 16,
        batch_size: int = 256,
        context_batch_size: int = 100,
        kl_lambda: float = 0.1,
        kl_reduction: str = "sum",
        learning_rate: float | Schedule = 3e-4,
        buffer_size: int = 100_000,
        tau: float = 0.005,
        gamma: float = 0.99,
        n_train_tasks: int = 100,
        n_test_tasks: int = 20,
        task_seed: int = 0,
        n_initial_steps: int = 2000,
        n_tasks_per_iteration: int = 5,
        n_prior_steps: int = 400,
        n_posterior_steps: int = 0,
        n_extra_posterior_steps: int = 600,
        gradient_steps: int = 2000,
        ent_coef: str | float = "auto",
        target_update_interval: int = 1,
        target_entropy: str | float = "auto",
        reward_scale: float = 1.0,
        use_next_obs_in_context: bool = False,
        normalize_context_rewards: bool = False,
        precision: str = "auto",
        freeze_encoder: bool = False,
        reward_decoder_coef: float = 0.0,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        check_policy_choice(policy, self.policy_aliases, ContextPolicy)
        arguments = dict(locals())
        check_arguments(
            {name: arguments[name] for name in PEARL_RULES if name in arguments}, PEARL_RULES, source="PEARL"
        )
        policy_kwargs = dict(policy_kwargs or {})
        if reward_decoder_coef > 0:
            policy_kwargs.setdefault("reward_decoder_net_arch", list(DEFAULT_REWARD_DECODER_NET_ARCH))
            if policy_kwargs["reward_decoder_net_arch"] is None:
                raise ValueError("reward_decoder_coef > 0 needs a reward decoder: reward_decoder_net_arch is None.")
        elif policy_kwargs.get("reward_decoder_net_arch") is not None:
            raise ValueError(
                "policy_kwargs sets reward_decoder_net_arch but reward_decoder_coef is 0, so the decoder would "
                "never train; set reward_decoder_coef > 0 or drop reward_decoder_net_arch."
            )
        check_argument_combination({name: arguments[name] for name in COMBINED_ARGUMENTS})
        super().__init__(
            policy,
            env,
            learning_rate,
            buffer_size=buffer_size,
            learning_starts=0,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=1,
            gradient_steps=gradient_steps,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=True,
            seed=seed,
            sde_support=False,
        )
        if self.env is not None:
            check_box_spaces("PEARL", self.observation_space, self.action_space)
            check_task_protocol(self.env)
        self.latent_dim = latent_dim
        self.meta_batch_size = meta_batch_size
        self.context_batch_size = context_batch_size
        self.kl_lambda = kl_lambda
        self.kl_reduction = kl_reduction
        self.n_train_tasks = n_train_tasks
        self.n_test_tasks = n_test_tasks
        self.task_seed = task_seed
        self.n_initial_steps = n_initial_steps
        self.n_tasks_per_iteration = n_tasks_per_iteration
        self.n_prior_steps = n_prior_steps
        self.n_posterior_steps = n_posterior_steps
        self.n_extra_posterior_steps = n_extra_posterior_steps
        self.ent_coef = ent_coef
        self.target_update_interval = target_update_interval
        self.target_entropy = target_entropy
        self.reward_scale = reward_scale
        self.use_next_obs_in_context = use_next_obs_in_context
        self.normalize_context_rewards = bool(normalize_context_rewards)
        self.context_reward_scale = 1.0
        self.precision = precision
        self.precision_reason = "set explicitly"
        self.freeze_encoder = bool(freeze_encoder)
        self.reward_decoder_coef = float(reward_decoder_coef)
        self.ent_coef_optimizer: th.optim.Optimizer | None = None
        self.n_iterations = 0
        self.train_tasks: list = []
        self.test_tasks: list = []
        if _init_setup_model:
            assert self.env is not None, "PEARL needs an environment to draw its tasks from."
            self.train_tasks, self.test_tasks = sample_task_sets(self.env, n_train_tasks, n_test_tasks, task_seed)
            self._setup_model()

    # -- construction -----------------------------------------------------------------------------------
    @property
    def steps_per_iteration(self) -> int:
        """Environment steps one iteration collects (over its ``n_tasks_per_iteration`` tasks)."""
        return self.n_tasks_per_iteration * (self.n_prior_steps + self.n_posterior_steps + self.n_extra_posterior_steps)

    @property
    def context_dim(self) -> int:
        """Features of one context transition (s, a, r[, s'])."""
        obs_dim = int(np.prod(self.observation_space.shape))
        action_dim = int(np.prod(self.action_space.shape))
        return obs_dim * (2 if self.use_next_obs_in_context else 1) + action_dim + 1

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        for reserved in ("latent_dim", "context_dim"):
            if reserved in self.policy_kwargs:
                raise ValueError(f"Pass {reserved} to PEARL itself, not in policy_kwargs.")
        if self.replay_buffer is None:
            self.replay_buffer = MultiTaskReplayBuffer(
                self.buffer_size,
                self.observation_space,  # type: ignore[arg-type]
                self.action_space,  # type: ignore[arg-type]
                n_tasks=self.n_train_tasks,
                encoder_capacity=max(self.n_initial_steps, self.n_prior_steps + self.n_posterior_steps),
                use_next_obs_in_context=self.use_next_obs_in_context,
                device=self.device,
            )
        self.policy = self.policy_class(  # type: ignore[assignment]
            self.observation_space,
            self.action_space,
            self.lr_schedule,
            latent_dim=self.latent_dim,
            context_dim=self.context_dim,
            **self.policy_kwargs,
        )
        self.policy = self.policy.to(self.device)
        self._create_aliases()
        self._resolve_precision()
        if self.freeze_encoder:
            self.encoder.requires_grad_(False)
        self._convert_train_freq()
        if self.target_entropy == "auto":
            self.target_entropy = -float(np.prod(self.action_space.shape))
        else:
            self.target_entropy = float(self.target_entropy)
        if isinstance(self.ent_coef, str):
            if not self.ent_coef.startswith("auto"):
                raise ValueError(f"ent_coef must be a float, 'auto' or 'auto_<initial value>', got {self.ent_coef!r}.")
            initial = float(self.ent_coef.split("_")[1]) if "_" in self.ent_coef else 1.0
            if initial <= 0:
                raise ValueError(f"The initial entropy coefficient must be > 0, got {initial}.")
            self.log_ent_coef = th.log(th.full((1,), initial, device=self.device)).requires_grad_(True)
            self.ent_coef_optimizer = th.optim.Adam([self.log_ent_coef], lr=self.lr_schedule(1))
        else:
            self.ent_coef_tensor = th.tensor(float(self.ent_coef), device=self.device)

    def _resolve_precision(self) -> None:
        """Replace ``precision="auto"`` with the format it picks for this model's critic shapes (and log it)."""
        if self.precision != "auto":
            return
        critic_input = int(np.prod(self.observation_space.shape)) + int(np.prod(self.action_space.shape))
        choice = choose_precision(
            self.device, critic_input, tuple(self.policy.net_arch), self.meta_batch_size * self.batch_size
        )
        self.precision, self.precision_reason = choice
        if self.verbose >= 1:
            print(f"precision='auto' chose {self.precision}: {self.precision_reason}")

    def _create_aliases(self) -> None:
        self.actor = self.policy.actor
        self.critic = self.policy.critic
        self.critic_target = self.policy.critic_target
        self.encoder = self.policy.encoder
        self.encoder.set_reward_scale(self.context_reward_scale)

    def _update_context_reward_scale(self) -> None:
        """``normalize_context_rewards``: the encoder's reward factor from every reward collected so far (not
        with ``freeze_encoder``: a frozen encoder keeps the scale it was trained or loaded with)."""
        if not self.normalize_context_rewards or self.freeze_encoder:
            return
        stored = self.replay_buffer.rewards[self.replay_buffer.is_transition]
        std = float(stored.std()) if stored.size > 1 else 0.0
        self.context_reward_scale = 1.0 / std if std > 1e-8 else 1.0
        self.encoder.set_reward_scale(self.context_reward_scale)

    # -- data collection --------------------------------------------------------------------------------
    @th.no_grad()
    def _draw_z(self, task_indices: np.ndarray, use_posterior: bool) -> th.Tensor:
        """z ``[len(task_indices), latent_dim]`` for the next collected episode of each task: from the
        prior, or z ~ q(z | c) with c drawn from the task's encoder buffer (from the prior while that is
        empty)."""
        z = th.empty(len(task_indices), self.latent_dim, device=self.device)
        has_context = self.replay_buffer.encoder_count[task_indices] > 0 if use_posterior else np.zeros(len(z), bool)
        from_prior, from_posterior = np.flatnonzero(~has_context), np.flatnonzero(has_context)
        if from_prior.size:
            z[th.as_tensor(from_prior, device=self.device)] = th.randn(
                len(from_prior), self.latent_dim, device=self.device
            )
        if from_posterior.size:
            context = self.replay_buffer.sample_context(task_indices[from_posterior], self.context_batch_size)
            mean, variance = self.encoder.posterior(context)
            z[th.as_tensor(from_posterior, device=self.device)] = mean + variance.sqrt() * th.randn_like(mean)
        return z

    def _collect(
        self, callback: BaseCallback, task_indices: np.ndarray, n_steps: int, use_posterior: bool, to_encoder: bool
    ) -> bool:
        """Run ``n_steps`` on each of the distinct training tasks ``task_indices`` side by side, task ``j`` in
        sub-env ``j`` with a z of its own (one policy forward per step for all of them); sub-envs beyond
        the tasks step too, and their data is dropped (callbacks see the active tasks' ``rewards``, ``dones``
        and ``infos`` only). Returns False if a callback asked to stop; a stop or an exception between steps
        closes the tasks' open episodes in the buffer (:meth:`MultiTaskReplayBuffer.end_episode`)."""
        try:
            return self._collect_steps(callback, task_indices, n_steps, use_posterior, to_encoder)
        finally:
            for task_index in task_indices:
                self.replay_buffer.end_episode(int(task_index))

    def _collect_steps(
        self, callback: BaseCallback, task_indices: np.ndarray, n_steps: int, use_posterior: bool, to_encoder: bool
    ) -> bool:
        """The step loop of :meth:`_collect`."""
        assert self.env is not None
        n_active = len(task_indices)
        for env_index, task_index in enumerate(task_indices):
            self.env.env_method("set_task", self.train_tasks[task_index], indices=[env_index])
        obs = self.env.reset()
        tasks = [self.train_tasks[task_index] for task_index in task_indices]
        check_finite_transitions({"reset observation": obs[:n_active]}, tasks, self.num_timesteps)
        self.policy.set_training_mode(False)
        z = th.zeros(self.env.num_envs, self.latent_dim, device=self.device)
        z[:n_active] = self._draw_z(task_indices, use_posterior)
        for step in range(n_steps):
            with th.no_grad():
                obs_tensor = th.as_tensor(obs, device=self.device)
                scaled_action = self.actor(self.policy.flatten_obs(obs_tensor), z).cpu().numpy()
            new_obs, all_rewards, all_dones, all_infos = self.env.step(self.policy.unscale_action(scaled_action))
            rewards, dones, infos = all_rewards[:n_active], all_dones[:n_active], all_infos[:n_active]
            self._check_step(rewards, new_obs[:n_active], dones, infos, tasks)
            self.num_timesteps += n_active
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            run_ends = step == n_steps - 1
            for env_index, task_index in enumerate(task_indices):
                done = bool(dones[env_index])
                info = infos[env_index]
                self.replay_buffer.add(
                    int(task_index),
                    obs[env_index],
                    info["terminal_observation"] if done else new_obs[env_index],
                    scaled_action[env_index],
                    float(rewards[env_index]),
                    terminated=done and not info.get("TimeLimit.truncated", False),
                    episode_end=done or run_ends,
                    to_encoder=to_encoder,
                )
            obs = new_obs
            finished = np.flatnonzero(dones)
            if finished.size:
                self._episode_num += finished.size
                z[th.as_tensor(finished, device=self.device)] = self._draw_z(task_indices[finished], use_posterior)
        self._last_obs = obs
        return True

    def _check_step(
        self, rewards: np.ndarray, new_obs: np.ndarray, dones: np.ndarray, infos: list[dict], tasks: list[Any]
    ) -> None:
        """Stop (:class:`~sb3_pearl.common.guards.NonFiniteError`) before a NaN or infinite reward or observation
        (terminal observations included) of the active sub-envs enters the buffer."""
        arrays = {"reward": rewards, "observation": new_obs}
        finished = np.flatnonzero(dones)
        if finished.size:
            terminal = np.stack([infos[index]["terminal_observation"] for index in finished])
            if not np.isfinite(terminal).all():
                arrays["terminal observation"] = np.array(new_obs, copy=True)
                arrays["terminal observation"][finished] = terminal
        check_finite_transitions(arrays, tasks, self.num_timesteps)

    def _collect_round(self, callback: BaseCallback, task_indices: np.ndarray) -> bool:
        """One iteration's collection on distinct tasks side by side: prior and posterior steps, then
        RL-only posterior steps."""
        for task_index in task_indices:
            self.replay_buffer.start_encoder_round(int(task_index))
        for n_steps, use_posterior, to_encoder in (
            (self.n_prior_steps, False, True),
            (self.n_posterior_steps, True, True),
            (self.n_extra_posterior_steps, True, False),
        ):
            if n_steps > 0 and not self._collect(callback, task_indices, n_steps, use_posterior, to_encoder):
                return False
        return True

    # -- meta-training ----------------------------------------------------------------------------------
    def initial_steps_missing(self) -> np.ndarray:
        """Per training task, the prior-z steps its initial collection still needs: ``n_initial_steps``
        for a task without data (all at first, or after loading a model without its replay buffer), the
        rest for one whose initial collection was stopped part-way, 0 once it is complete. A task whose ring
        has wrapped is past its initial collection (a round never wraps its own ring)."""
        stored = self.replay_buffer.sizes()
        started_only = (self.replay_buffer.filled < self.replay_buffer.buffer_size) & (stored < self.n_initial_steps)
        return np.where(started_only, self.n_initial_steps - stored, 0)

    def check_learn_budget(self, total_timesteps: int) -> None:
        """Raise a ValueError if training until ``total_timesteps`` steps (counted from zero, as
        :meth:`learn` counts them) would end within the initial collection of the training tasks that have
        not completed it (:meth:`initial_steps_missing`), before any gradient step; train.py calls it
        before a run folder exists."""
        missing = self.initial_steps_missing()
        short_tasks = int(np.count_nonzero(missing))
        initial_steps = int(missing.sum())
        if self.num_timesteps + initial_steps >= total_timesteps:
            needed = initial_steps + self.steps_per_iteration
            raise ValueError(
                f"learn({total_timesteps - self.num_timesteps}) would end within the initial collection "
                f"({initial_steps} steps: n_initial_steps={self.n_initial_steps} on {short_tasks} training "
                f"tasks without all of it), before any gradient step. Ask for at least {needed} steps (the initial "
                f"collection and one iteration of {self.steps_per_iteration}), or lower n_initial_steps or "
                "n_train_tasks."
            )

    def learn(
        self: SelfPEARL,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "PEARL",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfPEARL:
        """Meta-train until ``total_timesteps`` environment steps have been collected.

        Training tasks without data (all of them at first, or after loading a model without its replay
        buffer) first collect ``n_initial_steps`` each, and a task whose initial collection a callback
        stopped collects the rest (:meth:`initial_steps_missing`); then iterations run until the step budget is
        reached, each one finished whole. ``log_interval`` counts iterations. With a VecEnv of several
        envs, up to ``num_envs`` distinct tasks collect side by side (:func:`task_waves`).

        Each iteration logs the CPU seconds of its phases since the previous iteration's row:
        ``time/collect_s`` (the first row includes the initial collection), ``time/train_s`` (the gradient
        steps) and ``time/eval_s`` (the iteration callbacks' ``on_iteration_end``: the meta-tests).
        """
        if total_timesteps < 1:
            raise ValueError(f"learn(total_timesteps={total_timesteps}): ask for at least 1 environment step.")
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        assert self.env is not None, "Set an environment (model.set_env) before calling learn()."
        self.check_learn_budget(total_timesteps)
        missing = self.initial_steps_missing()
        callback.on_training_start(locals(), globals())
        width = self.env.num_envs
        clock = PhaseClock()
        keep_going = True
        with clock.phase("collect"):
            # Tasks short by the same number of steps collect side by side; a task with part of its
            # initial collection (fewer steps missing than all) goes on with the same encoder round.
            for n_steps in sorted(set(missing[missing > 0].tolist()), reverse=True):
                for wave in task_waves(np.flatnonzero(missing == n_steps), width):
                    if n_steps == self.n_initial_steps:
                        for task_index in wave:
                            self.replay_buffer.start_encoder_round(int(task_index))
                    keep_going = self._collect(callback, wave, int(n_steps), False, True)
                    if not keep_going:
                        break
                if not keep_going:
                    break
        while keep_going and self.num_timesteps < total_timesteps:
            with clock.phase("collect"):
                draws = np.random.randint(0, self.n_train_tasks, size=self.n_tasks_per_iteration)
                for wave in task_waves(draws, width):
                    keep_going = self._collect_round(callback, wave)
                    if not keep_going:
                        break
            if not keep_going:
                break
            self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
            with clock.phase("train"):
                self._update_context_reward_scale()
                self.train(self.gradient_steps, self.batch_size)
            self.n_iterations += 1
            with clock.phase("eval"):
                for iteration_callback in iteration_callbacks(callback):
                    keep_going = iteration_callback.on_iteration_end() and keep_going
            clock.record(self.logger)
            self.logger.record("time/iterations", self.n_iterations, exclude="tensorboard")
            if log_interval > 0 and self.n_iterations % log_interval == 0:
                self.dump_logs()
            for iteration_callback in iteration_callbacks(callback):
                iteration_callback.on_iteration_logged()
        callback.on_training_end()
        return self

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        """SB3's callback set-up, with a progress bar that advances by the steps that count: a wave of
        fewer tasks than sub-envs steps every sub-env, but only the tasks' steps are timesteps."""
        if progress_bar:
            if callback is None:
                callbacks: list[BaseCallback] = []
            elif isinstance(callback, list):
                callbacks = list(callback)
            else:
                callbacks = [callback if isinstance(callback, BaseCallback) else ConvertCallback(callback)]
            callback = CallbackList([*callbacks, TimestepProgressBarCallback()])
        return super()._init_callback(callback, progress_bar=False)

    def _autocast(self) -> th.autocast:
        """Autocast context of the networks' forward passes: bf16 for ``precision="bf16"``, else a no-op."""
        return th.autocast(self.device.type, dtype=th.bfloat16, enabled=self.precision == "bf16")

    def _entropy_coefficient(self, log_prob: th.Tensor) -> tuple[th.Tensor, th.Tensor | None]:
        """The current coefficient (detached) and, when it is learned, its loss on this batch."""
        if self.ent_coef_optimizer is None:
            return self.ent_coef_tensor, None
        ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
        return self.log_ent_coef.detach().exp(), ent_coef_loss

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        """``gradient_steps`` updates of encoder, critics, actor and entropy coefficient on meta-batches."""
        if gradient_steps == 0:
            return
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer, self.encoder.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        # Statistics stay on the device and are read once at the end (no synchronisation per step).
        totals = {
            name: th.zeros((), device=self.device)
            for name in ("critic", "actor", "ent_coef", "ent_coef_loss", "reward_decoder")
        }
        kl_per_dim = th.zeros(self.latent_dim, device=self.device)
        variance_per_dim = th.zeros(self.latent_dim, device=self.device)
        critic_parameters = list(self.critic.parameters())
        losses = LossWatch(
            ("critic loss", "KL term", "actor loss", "entropy coefficient loss", "reward decoder loss"), self.device
        )
        first_update = self._n_updates
        no_loss = th.zeros((), device=self.device)  # stands in for the entropy loss of a fixed coefficient

        for step in range(gradient_steps):
            tasks = np.random.choice(self.n_train_tasks, self.meta_batch_size, replace=False)
            context = self.replay_buffer.sample_context(tasks, self.context_batch_size)
            batch = self.replay_buffer.sample(tasks, batch_size)
            obs = self.policy.flatten_obs(batch.observations)
            next_obs = self.policy.flatten_obs(batch.next_observations)

            # q(z | c) per task, reparameterised sample; z is [tasks, 1, latent] and broadcasts over samples.
            # Network forward passes run under autocast (bf16 precision); every module returns fp32, so
            # the Gaussian maths, losses and targets stay in fp32 and backward runs outside autocast.
            with self._autocast():
                mean, variance = self.encoder.posterior(context)
                z = (mean + variance.sqrt() * th.randn_like(mean)).unsqueeze(1)
                z_detached = z.detach()
                kl = kl_to_standard_normal(mean, variance)
                actions_pi, log_prob = self.actor.action_log_prob(obs, z_detached)
            ent_coef, ent_coef_loss = self._entropy_coefficient(log_prob)
            if ent_coef_loss is not None:
                assert self.ent_coef_optimizer is not None
                self.ent_coef_optimizer.zero_grad()
                ent_coef_loss.backward()
                self.ent_coef_optimizer.step()
                totals["ent_coef_loss"] += ent_coef_loss.detach()

            with th.no_grad(), self._autocast():
                next_actions, next_log_prob = self.actor.action_log_prob(next_obs, z_detached)
                next_q = th.cat(self.critic_target(next_obs, next_actions, z_detached), dim=-1).min(
                    dim=-1, keepdim=True
                )[0]
                next_q = next_q - ent_coef * next_log_prob.unsqueeze(-1)
                target_q = self.reward_scale * batch.rewards + (1 - batch.dones) * self.gamma * next_q

            # The critic loss (sum of the Q networks' MSEs, as in the original code) trains the encoder
            # through z, together with the KL term summed over tasks and latent dimensions.
            with self._autocast():
                current_q = self.critic(obs, batch.actions, z)
            critic_loss = sum(F.mse_loss(q, target_q) for q in current_q)
            kl_per_task = kl.sum(dim=-1)
            kl_term = kl_per_task.sum() if self.kl_reduction == "sum" else kl_per_task.mean()
            encoder_critic_loss = critic_loss + self.kl_lambda * kl_term
            decoder_loss = no_loss
            if self.reward_decoder_coef > 0:
                decoder_loss = self._reward_decoder_loss(obs, batch.actions, next_obs, batch.rewards, z)
                encoder_critic_loss = encoder_critic_loss + self.reward_decoder_coef * decoder_loss
            self.critic.optimizer.zero_grad()
            self.encoder.optimizer.zero_grad()
            encoder_critic_loss.backward()
            self.critic.optimizer.step()
            if not self.freeze_encoder:
                self.encoder.optimizer.step()

            # Critic weights are frozen for the actor loss: their gradients would be discarded anyway.
            for parameter in critic_parameters:
                parameter.requires_grad_(False)
            with self._autocast():
                q_pi = th.cat(self.critic(obs, actions_pi, z_detached), dim=-1).min(dim=-1)[0]
            actor_loss = (ent_coef * log_prob - q_pi).mean()
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            for parameter in critic_parameters:
                parameter.requires_grad_(True)

            self._n_updates += 1
            if self._n_updates % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)

            losses.update(
                step,
                (critic_loss, kl_term, actor_loss, no_loss if ent_coef_loss is None else ent_coef_loss, decoder_loss),
            )
            totals["reward_decoder"] += decoder_loss.detach()
            totals["critic"] += critic_loss.detach()
            totals["actor"] += actor_loss.detach()
            totals["ent_coef"] += ent_coef.detach().squeeze()
            kl_per_dim += kl.detach().mean(dim=0)
            variance_per_dim += variance.detach().mean(dim=0)

        losses.check(first_update, self.num_timesteps)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/critic_loss", (totals["critic"] / gradient_steps).item())
        self.logger.record("train/actor_loss", (totals["actor"] / gradient_steps).item())
        self.logger.record("train/ent_coef", (totals["ent_coef"] / gradient_steps).item())
        if self.ent_coef_optimizer is not None:
            self.logger.record("train/ent_coef_loss", (totals["ent_coef_loss"] / gradient_steps).item())
        if self.reward_decoder_coef > 0:
            self.logger.record("train/reward_decoder_loss", (totals["reward_decoder"] / gradient_steps).item())
        mean_kl = (kl_per_dim / gradient_steps).tolist()
        mean_variance = (variance_per_dim / gradient_steps).tolist()
        self.logger.record("train/kl", float(np.sum(mean_kl)))
        for dim, (kl_value, variance_value) in enumerate(zip(mean_kl, mean_variance, strict=True)):
            self.logger.record(f"train/kl_dim_{dim}", kl_value)
            self.logger.record(f"train/posterior_var_dim_{dim}", variance_value)

    def _reward_decoder_loss(
        self, obs: th.Tensor, actions: th.Tensor, next_obs: th.Tensor, rewards: th.Tensor, z: th.Tensor
    ) -> th.Tensor:
        """Mean squared error of the reward decoder on a meta-batch (``[tasks, batch, ...]``, z ``[tasks, 1,
        latent]``, reparameterised so that the error trains the encoder), rewards scaled as the encoder
        sees them."""
        decoder = self.policy.reward_decoder
        assert decoder is not None, "reward_decoder_coef > 0 builds the policy with a reward decoder"
        parts = [obs, actions, next_obs] if self.use_next_obs_in_context else [obs, actions]
        with self._autocast():
            predicted = decoder(th.cat(parts, dim=-1), z)
        return F.mse_loss(predicted, rewards * self.context_reward_scale)

    # -- meta-test --------------------------------------------------------------------------------------
    def adapt(
        self,
        env: gym.Env | VecEnv,
        n_steps: int = 200,
        posterior: str = DEFAULT_POSTERIOR,
        seed: int | None = None,
    ) -> np.ndarray:
        """Adapt to the env's current task: explore with z from the prior, then fix z to the posterior.

        The policy explores for ``n_steps`` steps (z redrawn from N(0, I) at every episode start), the
        encoder maps those transitions to per-transition Gaussian factors, and z is set to the
        product-of-Gaussians posterior mean (``"product"``, PEARL's, the default), to the mean of the
        factors' means (``posterior="mean"``, the paper's protocol), to a draw from that posterior
        (``"sample"``), or to a draw after an exploration whose z follows the posterior episode by episode
        (``"online"``, the original PEARL code's evaluation; see :meth:`infer_z_estimates`). Afterwards
        :meth:`predict` acts with that z.

        :param env: the env whose current task (``set_task``) is explored; it is reset first.
        :param n_steps: exploration steps.
        :param posterior: one of :data:`POSTERIOR_ESTIMATES`.
        :param seed: if given, seeds the env reset and the exploration's z and action noise (from a
            generator of its own: the global random state is untouched), so that adaptation is reproducible.
        :return: the adapted z, shape ``(latent_dim,)``.
        """
        vec_env = env if isinstance(env, VecEnv) else DummyVecEnv([lambda: env])
        if vec_env.num_envs != 1:
            raise ValueError(
                f"adapt() explores one env, got a VecEnv of {vec_env.num_envs}; "
                "infer_z() adapts to one task per sub-env."
            )
        z = self.infer_z(vec_env, n_steps, posterior, seed)[0]
        self.policy.set_z(z)
        return z.cpu().numpy()

    def infer_z(
        self, env: VecEnv, n_steps: int = 200, posterior: str = DEFAULT_POSTERIOR, seed: int | None = None
    ) -> th.Tensor:
        """:meth:`adapt` for every sub-env of ``env`` side by side: ``z [num_envs, latent_dim]``, one per task.

        Every sub-env explores its current task for ``n_steps`` steps (one policy forward per step for all
        of them) and its transitions give its own posterior. With ``seed``, sub-env ``j`` is reset with
        ``seed + j`` and draws its exploration noise from a generator seeded ``seed + j``, so each sub-env's
        result is the one a single-env ``adapt(..., seed=seed + j)`` gives (up to float rounding of the
        batched forward), whatever the VecEnv's width. The policy's own z is left as it is.
        """
        return self.infer_z_estimates(env, n_steps, (posterior,), seed)[posterior]

    def infer_z_estimates(
        self, env: VecEnv, n_steps: int, estimates: Sequence[str], seed: int | None = None
    ) -> dict[str, th.Tensor]:
        """:meth:`infer_z` for several estimates at once, ``{estimate: z [num_envs, latent_dim]}``.

        The estimates (:data:`POSTERIOR_ESTIMATES`) of one exploration with z from the prior:

        - ``"mean"``: the mean of the per-transition factor means (the paper's formula);
        - ``"product"``: the mean of the product-of-Gaussians posterior q(z | c) (PEARL's);
        - ``"sample"``: one draw from that posterior.

        ``"online"`` explores on its own, as the original PEARL code's evaluation does: z starts from the
        prior and is redrawn from the posterior of everything explored so far at the end of each
        exploration episode; z is then a draw from the final posterior. ``mean``, ``product`` and
        ``sample`` share one exploration, so they differ only in how z is read from the same context.
        """
        if not estimates:
            raise ValueError(f"No posterior estimate asked for; allowed: {', '.join(POSTERIOR_ESTIMATES)}.")
        check_posterior_estimates(estimates)
        if "mean" in estimates and self.encoder.aggregation != "product":
            raise ValueError(
                f"The 'mean' estimate averages per-transition factors, which an encoder with "
                f"context_aggregation={self.encoder.aggregation!r} does not have; use product, sample or online."
            )
        self._prepare_meta_test(env, n_steps)
        found: dict[str, th.Tensor] = {}
        with th.no_grad():
            shared = [estimate for estimate in estimates if estimate != "online"]
            if shared:
                generators = self.env_generators(env.num_envs, seed)
                context = self._explore(env, n_steps, seed, generators, online=False)
                if "mean" in shared:
                    means, variances = self.encoder.factors(context)
                    found["mean"] = means.mean(dim=1)
                    mean, variance = product_of_gaussians(means, variances, dim=1)
                else:
                    mean, variance = self.encoder.posterior(context)
                found["product"] = mean
                if "sample" in shared:
                    found["sample"] = self._sample(mean, variance, generators)
            if "online" in estimates:
                generators = self.env_generators(env.num_envs, seed)
                context = self._explore(env, n_steps, seed, generators, online=True)
                found["online"] = self._sample(*self.encoder.posterior(context), generators)
        return {estimate: found[estimate] for estimate in estimates}

    def explore_context(self, env: VecEnv, n_steps: int = 200, seed: int | None = None) -> th.Tensor:
        """The context that the meta-test's exploration collects in every sub-env, ``[num_envs, n_steps,
        context_dim]``: the transitions from which :meth:`infer_z`'s ``mean``, ``product`` and ``sample``
        estimates are read (each row ``(s, a, r[, s'])``, the action scaled to [-1, 1], the reward raw).

        z is drawn from the prior at every episode start. With ``seed``, sub-env ``j`` is reset with ``seed + j``
        and explores with noise from a generator seeded ``seed + j``, as in :meth:`infer_z`, so that the
        context is the one the same call to :meth:`infer_z` explores. Useful to inspect or reuse what a
        posterior was computed from (``self.encoder.posterior(context)``).
        """
        self._prepare_meta_test(env, n_steps)
        with th.no_grad():
            return self._explore(env, n_steps, seed, self.env_generators(env.num_envs, seed), online=False)

    def _prepare_meta_test(self, env: VecEnv, n_steps: int) -> None:
        """Checks a meta-test's env and length, and puts the networks in evaluation mode."""
        if n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {n_steps}.")
        check_for_correct_spaces(env, self.observation_space, self.action_space)
        self.policy.set_training_mode(False)

    def _explore(
        self, env: VecEnv, n_steps: int, seed: int | None, generators: list[th.Generator] | None, online: bool
    ) -> th.Tensor:
        """``n_steps`` of exploration in every sub-env at once: the context ``[num_envs, n_steps, context_dim]``.

        z starts from the prior in each sub-env and, at the end of each of its episodes, is drawn again from
        the prior, or (``online``) from the posterior of the sub-env's context so far."""
        if seed is not None:
            env.seed(seed)
        obs = env.reset()
        z = self._prior_z(env.num_envs, generators)
        context = th.empty((env.num_envs, n_steps, self.context_dim), device=self.device)
        for step in range(n_steps):
            obs_tensor = self.policy.flatten_obs(th.as_tensor(obs, device=self.device))
            scaled_action = self.act(obs_tensor, z, deterministic=False, generators=generators)
            new_obs, rewards, dones, infos = env.step(self.policy.unscale_action(scaled_action.cpu().numpy()))
            check_finite_transitions(
                {"reward": rewards, "observation": new_obs},
                lambda: env.env_method("get_task"),
                step,
                source="the meta-test env (the count is the exploration step)",
            )
            rewards_tensor = th.as_tensor(rewards, dtype=th.float32, device=self.device).unsqueeze(-1)
            parts = [obs_tensor, scaled_action, rewards_tensor]
            finished = np.flatnonzero(dones)
            if self.use_next_obs_in_context:
                next_obs = np.array(new_obs, copy=True)
                for index in finished:
                    next_obs[index] = infos[index]["terminal_observation"]
                parts.append(self.policy.flatten_obs(th.as_tensor(next_obs, device=self.device)))
            context[:, step] = th.cat(parts, dim=-1)
            obs = new_obs
            for index in finished:
                own = None if generators is None else [generators[index]]
                if online:
                    mean, variance = self.encoder.posterior(context[index, : step + 1])
                    z[index] = self._sample(mean.unsqueeze(0), variance.unsqueeze(0), own)[0]
                else:
                    z[index] = self._prior_z(1, own)[0]
        return context

    def _sample(self, mean: th.Tensor, variance: th.Tensor, generators: list[th.Generator] | None) -> th.Tensor:
        """Draws ``mean + sqrt(variance) * noise`` per row, the noise of row ``j`` from ``generators[j]``."""
        return mean + variance.sqrt() * self._prior_z(len(mean), generators)

    @staticmethod
    def env_generators(n_envs: int, seed: int | None) -> list[th.Generator] | None:
        """One CPU generator per sub-env, seeded ``seed + j`` (None without a seed: the global stream)."""
        if seed is None:
            return None
        return [th.Generator().manual_seed(seed + index) for index in range(n_envs)]

    def _prior_z(self, n: int, generators: list[th.Generator] | None) -> th.Tensor:
        """``n`` draws of z from N(0, I): from the global stream, or draw ``j`` from ``generators[j]``."""
        if generators is None:
            return th.randn(n, self.latent_dim, device=self.device)
        return th.stack([th.randn(self.latent_dim, generator=generator) for generator in generators]).to(self.device)

    def act(
        self,
        obs: th.Tensor,
        z: th.Tensor,
        deterministic: bool,
        generators: list[th.Generator] | None = None,
    ) -> th.Tensor:
        """Scaled actions ``[n_envs, action_dim]`` for flat observations ``[n_envs, obs_dim]``, each sub-env
        with its own task variable ``z [n_envs, latent_dim]``; the noise of row ``j`` comes from
        ``generators[j]`` if given."""
        noise = None
        if generators is not None and not deterministic:
            action_dim = int(np.prod(self.action_space.shape))
            noise = th.stack([th.randn(action_dim, generator=generator) for generator in generators]).to(self.device)
        return self.actor.action_log_prob(obs, z, deterministic=deterministic, noise=noise)[0]

    def load_encoder(self, source: PEARL | str | pathlib.Path) -> None:
        """Copy the context encoder of another PEARL model (or of the model saved at ``source``) into this one,
        with the reward scale it reads its context with (``context_reward_scale``, under
        ``normalize_context_rewards``).

        :raises ValueError: if the encoders differ in shape (context dimension, layers, latent dimension), or
            one model normalises its context rewards and the other does not.
        """
        model = source if isinstance(source, PEARL) else PEARL.load(source, device=self.device)
        if model.normalize_context_rewards != self.normalize_context_rewards:
            raise ValueError(
                f"The source has normalize_context_rewards={model.normalize_context_rewards}, this model "
                f"{self.normalize_context_rewards}: a copied encoder reads its context rewards at the scale it "
                "was trained with, so both must normalise them or neither."
            )
        encoder = model.encoder
        ours, theirs = self.encoder.state_dict(), encoder.state_dict()
        shapes = {name: tuple(value.shape) for name, value in ours.items()}
        their_shapes = {name: tuple(value.shape) for name, value in theirs.items()}
        if shapes != their_shapes:
            raise ValueError(
                f"The source's encoder has the parameter shapes {their_shapes}, this model's {shapes}: the "
                "context (observation and action dims, use_next_obs_in_context), encoder_net_arch, context_aggregation "
                "and latent_dim must match."
            )
        self.encoder.load_state_dict(theirs)
        self.context_reward_scale = model.context_reward_scale
        self.encoder.set_reward_scale(self.context_reward_scale)

    # -- saving -----------------------------------------------------------------------------------------
    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Sequence[str] | None = None,
        include: Sequence[str] | None = None,
    ) -> None:
        """SB3's ``save``, plus a copy as plain data (``stored_as_data``) of everything SB3 would only keep
        pickled, so that :meth:`load` can restore the model without unpickling (see :meth:`load`)."""
        self.stored_as_data = self._plain_record()
        super().save(path, exclude, include)

    def _plain_record(self) -> dict[str, Any]:
        """The spaces, the policy's name and arguments, the task sets and the episode statistics as data;
        an entry that is not plain data (tasks that are objects of their own, say) is None."""

        def plain_or_none(encode: Any, value: Any) -> Any:
            try:
                return encode(value)
            except NotPlainData:
                return None

        policy_name = next((name for name, cls in self.policy_aliases.items() if cls is self.policy_class), None)
        return {
            "observation_space": box_to_plain(self.observation_space),  # type: ignore[arg-type]
            "action_space": box_to_plain(self.action_space),  # type: ignore[arg-type]
            "policy": policy_name,
            "policy_kwargs": plain_or_none(kwargs_to_plain, self.policy_kwargs),
            "tasks": plain_or_none(to_plain, {"train": self.train_tasks, "test": self.test_tasks}),
            "ep_info_buffer": plain_or_none(to_plain, list(self.ep_info_buffer or [])),
            "ep_success_buffer": plain_or_none(to_plain, list(self.ep_success_buffer or [])),
        }

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfPEARL],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        safe: bool = True,
        **kwargs: Any,
    ) -> SelfPEARL:
        """Load a model saved with :meth:`save`; ``kwargs`` replace saved attributes (``precision="auto"``
        decides the precision again on this machine).

        ``kwargs`` may be any constructor argument but those that shape the saved networks or tasks
        (``NETWORK_SHAPING_ARGUMENTS``); each is checked as the constructor checks it, and the settings
        they make with the saved ones are checked together (:func:`check_argument_combination`; a positive
        ``reward_decoder_coef`` needs a model saved with the decoder, whereas 0 on such a model leaves the
        decoder untrained). Anything else is refused with a ``ValueError``.

        With ``safe=True`` (the default) nothing in the file is unpickled: the entries SB3 stores pickled
        are rebuilt from the plain copy :meth:`save` adds, network weights are read with
        ``torch.load(weights_only=True)``, and a file with any other pickled entry (or saved without the
        plain copy, or whose tasks are not plain data) is refused with the entries named. ``safe=False``
        is SB3's own loading, which unpickles them: only for files you trust, because a pickle can run
        any code on this machine.
        """
        cls._check_load_kwargs(kwargs)
        if safe:
            if isinstance(path, io.BufferedIOBase):
                raise ValueError("PEARL.load(safe=True) needs a path to the zip, not a file object.")
            custom_objects = {
                **cls._rebuilt_entries(pathlib.Path(path), custom_objects or {}),
                **(custom_objects or {}),
            }
        model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        check_argument_combination({name: getattr(model, name) for name in COMBINED_ARGUMENTS})
        if model.reward_decoder_coef > 0 and model.policy.reward_decoder is None:
            raise ValueError(
                "PEARL.load: reward_decoder_coef > 0 needs the reward decoder, and this model was saved without "
                "one (it is built with the networks: set reward_decoder_coef when the model is constructed)."
            )
        return model

    @classmethod
    def _check_load_kwargs(cls, kwargs: dict[str, Any]) -> None:
        """Refuse ``load`` keyword arguments that are no constructor argument, that shape the saved networks,
        or whose value the constructor would refuse (SB3 sets them as attributes, past those checks)."""
        allowed = [
            name
            for name in inspect.signature(cls.__init__).parameters
            if name not in ("self", "env", "_init_setup_model")
        ]
        unknown = sorted(set(kwargs) - set(allowed))
        if unknown:
            changeable = [name for name in allowed if name not in NETWORK_SHAPING_ARGUMENTS]
            raise ValueError(f"PEARL.load: unknown argument(s) {', '.join(unknown)}; allowed: {', '.join(changeable)}.")
        shaping = sorted(set(kwargs) & set(NETWORK_SHAPING_ARGUMENTS))
        if shaping:
            raise ValueError(
                f"PEARL.load: {', '.join(shaping)} shape(s) the saved networks or tasks and cannot change on load; "
                "build a new PEARL for other ones (load_encoder reuses a trained encoder)."
            )
        check_arguments(
            {name: kwargs[name] for name in PEARL_RULES if name in kwargs}, PEARL_RULES, source="PEARL.load"
        )

    @classmethod
    def _rebuilt_entries(cls, path: pathlib.Path, given: dict[str, Any]) -> dict[str, Any]:
        """The replacements of a zip's pickled entries, from its plain record; refuses what cannot be rebuilt."""
        if not path.is_file() and path.with_suffix(".zip").is_file():
            path = path.with_suffix(".zip")
        try:
            data, pickled = pickled_entries(path)
        except (zipfile.BadZipFile, KeyError, ValueError) as error:
            raise ValueError(f"{path} is not a model zip saved by PEARL.save ({error}).") from error
        missing = [name for name in ("latent_dim", "kl_lambda", "n_train_tasks") if name not in data]
        if missing:
            raise ValueError(
                f"{path} is not a PEARL model: its data has no {', '.join(missing)}. Load it with the class that "
                "saved it (SB3's SAC.load, MAMLPPO.load, RL2.load, ...)."
            )
        record = data.get("stored_as_data")
        if not isinstance(record, dict):
            raise ValueError(
                f"{path} has no plain copy of its pickled entries ({', '.join(pickled)}): it was saved by an older "
                "version or by SB3 itself. Load it with safe=False only if you trust the file (unpickling runs "
                "code), then save it again."
            )
        rebuilt: dict[str, Any] = {
            "lr_schedule": None,  # _setup_model rebuilds both from learning_rate and train_freq's value 1
            "train_freq": 1,
            "_last_obs": None,
            "_last_episode_starts": None,
            "observation_space": box_from_plain(record["observation_space"]),
            "action_space": box_from_plain(record["action_space"]),
        }
        if record.get("policy") in cls.policy_aliases:
            rebuilt["policy_class"] = cls.policy_aliases[record["policy"]]
        if record.get("policy_kwargs") is not None:
            rebuilt["policy_kwargs"] = kwargs_from_plain(record["policy_kwargs"])
        if record.get("tasks") is not None:
            tasks = from_plain(record["tasks"])
            rebuilt["train_tasks"], rebuilt["test_tasks"] = tasks["train"], tasks["test"]
        for name in ("ep_info_buffer", "ep_success_buffer"):
            if record.get(name) is not None:
                rebuilt[name] = deque(from_plain(record[name]), maxlen=int(data.get("_stats_window_size", 100)))
        unknown = [key for key in pickled if key not in rebuilt and key not in given]
        if unknown:
            raise ValueError(
                f"{path} stores {', '.join(unknown)} pickled, which PEARL.load(safe=True) does not unpickle (a "
                "pickle can run any code). Pass them as custom_objects, or load with safe=False if you trust the file."
            )
        return {key: value for key, value in rebuilt.items() if key in pickled}

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "actor", "critic", "critic_target", "encoder"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "actor.optimizer", "critic.optimizer", "encoder.optimizer"]
        if self.ent_coef_optimizer is not None:
            return [*state_dicts, "ent_coef_optimizer"], ["log_ent_coef"]
        return state_dicts, ["ent_coef_tensor"]

    def load_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase, truncate_last_traj: bool = True) -> None:
        """Load a :class:`MultiTaskReplayBuffer` saved with :meth:`save_replay_buffer`."""
        buffer = load_from_pkl(path, self.verbose)
        if not isinstance(buffer, MultiTaskReplayBuffer):
            raise TypeError(f"Expected a MultiTaskReplayBuffer, the file holds a {type(buffer).__name__}.")
        expected = (
            self.n_train_tasks,
            int(np.prod(self.observation_space.shape)),
            int(np.prod(self.action_space.shape)),
        )
        found = (buffer.n_tasks, buffer.obs_dim, buffer.action_dim)
        if found != expected:
            raise ValueError(
                f"The replay buffer holds (tasks, obs dim, action dim) = {found}, the model expects {expected}."
            )
        buffer.device = self.device
        self.replay_buffer = buffer


def task_waves(draws: np.ndarray, width: int) -> list[np.ndarray]:
    """Split task draws into waves of at most ``width`` distinct tasks that collect side by side.

    A task drawn twice cannot collect in two sub-envs at once (its ring buffer is written in order), so
    each repeat goes into a later wave than the one before it; otherwise the earliest wave with room takes
    it. Each task's collection rounds keep their order, and every draw collects exactly once.
    """
    if width < 1:
        raise ValueError(f"width must be >= 1, got {width}.")
    waves: list[list[int]] = []
    last_wave: dict[int, int] = {}
    for task in np.asarray(draws, dtype=np.int64).tolist():
        index = last_wave.get(task, -1) + 1
        while index < len(waves) and len(waves[index]) >= width:
            index += 1
        if index == len(waves):
            waves.append([])
        waves[index].append(task)
        last_wave[task] = index
    return [np.array(wave, dtype=np.int64) for wave in waves]


class TimestepProgressBarCallback(ProgressBarCallback):
    """SB3's progress bar, advanced by the growth of ``num_timesteps`` instead of ``num_envs`` per step."""

    def _on_training_start(self) -> None:
        super()._on_training_start()
        self.counted = self.model.num_timesteps

    def _on_step(self) -> bool:
        self.pbar.update(self.model.num_timesteps - self.counted)
        self.counted = self.model.num_timesteps
        return True

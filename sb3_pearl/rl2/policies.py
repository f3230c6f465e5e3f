"""RL2's recurrent policy: sb3-contrib's recurrent actor-critic with GRUs in place of its LSTMs.

sb3-contrib's ``RecurrentActorCriticPolicy`` (and ``RecurrentPPO``'s rollout buffer) carry LSTM state
pairs ``(h, c)``. RL2 uses a GRU, which has only ``h``; :class:`GRUWithLSTMInterface` gives a GRU the
LSTM's call signature (``c`` is carried along unchanged, all zeros), so the rest of sb3-contrib works as
it is: sequence batching, state resets at episode starts, save and load.
"""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3.common.type_aliases import Schedule
from torch import nn


class GRUWithLSTMInterface(nn.Module):
    """A multi-layer GRU called like ``nn.LSTM``: ``(input, (h, c)) -> (output, (h', c))``.

    :param input_size: features per time step.
    :param hidden_size: units per layer.
    :param num_layers: stacked GRU layers.
    :param gru_kwargs: further ``nn.GRU`` arguments (not ``batch_first``: sb3-contrib feeds time first).
    """

    def __init__(self, input_size: int, hidden_size: int, num_layers: int = 1, **gru_kwargs: Any):
        super().__init__()
        if gru_kwargs.get("batch_first"):
            raise ValueError("batch_first=True is not supported: sb3-contrib passes sequences time first.")
        self.gru = nn.GRU(input_size, hidden_size, num_layers=num_layers, **gru_kwargs)
        self.input_size = input_size
        self.hidden_size = hidden_size
        self.num_layers = num_layers

    def forward(
        self, inputs: th.Tensor, states: tuple[th.Tensor, th.Tensor]
    ) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        hidden, cell = states
        output, hidden = self.gru(inputs, hidden.contiguous())
        return output, (hidden, cell)


class GRUActorCriticPolicy(RecurrentActorCriticPolicy):
    """``RecurrentActorCriticPolicy`` with GRUs: the actor's recurrent layer and, if enabled, the critic's.

    Takes ``RecurrentActorCriticPolicy``'s arguments; ``lstm_hidden_size``, ``n_lstm_layers`` and
    ``lstm_kwargs`` size the GRUs (the names are sb3-contrib's).
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        *args: Any,
        **kwargs: Any,
    ):
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)
        size, layers = self.lstm_actor.hidden_size, self.lstm_actor.num_layers
        self.lstm_actor = GRUWithLSTMInterface(self.features_dim, size, layers, **self.lstm_kwargs)
        if self.lstm_critic is not None:
            self.lstm_critic = GRUWithLSTMInterface(self.features_dim, size, layers, **self.lstm_kwargs)
        # The parent built its optimizer over the LSTMs' parameters; rebuild it over the GRUs'.
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

"""Small networks and batches shared by the loss tests."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Bounded, Categorical

from pg_modules.modules import (
    action_value_critic,
    categorical_actor,
    state_action_value_critic,
    tanh_normal_actor,
    value_critic,
)

OBS, N_ACTIONS, ACT_DIM, HIDDEN = 4, 3, 2, 6
SHAPE = (3, 12)


def mlp(n_in: int, n_out: int) -> nn.Module:
    return nn.Sequential(nn.Linear(n_in, 8), nn.Tanh(), nn.Linear(8, n_out))


def discrete_actor(in_key="observation", n_in=OBS):
    """Softmax policy over ``N_ACTIONS`` (closed-form entropy), integer actions."""
    return categorical_actor(mlp(n_in, N_ACTIONS), Categorical(N_ACTIONS), in_key)


def continuous_actor(in_key="observation", n_in=OBS):
    """TanhNormal policy (no closed-form entropy: the losses sample it)."""
    return tanh_normal_actor(mlp(n_in, 2 * ACT_DIM), Bounded(-1.0, 1.0, (ACT_DIM,)), in_key)


def state_value(in_key="observation", n_in=OBS):
    return value_critic(mlp(n_in, 1), in_key)


def action_value(in_key="observation", n_in=OBS):
    return action_value_critic(mlp(n_in, N_ACTIONS), in_key)


def state_action_value(in_key="observation", n_in=OBS):
    return state_action_value_critic(mlp(n_in + ACT_DIM, 1), (in_key, "action"))


def transitions(shape=SHAPE, seed=0) -> TensorDict:
    """``[B, T]`` steps of several episodes: terminations, truncations, unfinished ends."""
    g = torch.Generator().manual_seed(seed)
    states = torch.randn(*shape[:-1], shape[-1] + 1, OBS, generator=g)
    done = torch.rand(*shape, 1, generator=g) < 0.2
    terminated = done & (torch.rand(*shape, 1, generator=g) < 0.6)  # the other ends are truncations
    next_observation = states[..., 1:, :].clone()
    ends = done.squeeze(-1)
    next_observation[ends] = torch.randn(int(ends.sum()), OBS, generator=g)
    return TensorDict(
        {
            "observation": states[..., :-1, :],
            "next": {
                "observation": next_observation,
                "reward": torch.randn(*shape, 1, generator=g),
                "done": done,
                "terminated": terminated,
            },
        },
        list(shape),
    )


def with_actions(td: TensorDict, actor, seed=0) -> TensorDict:
    """Adds actions sampled from ``actor`` (its own format: index, one-hot or vector) and a
    behaviour log-probability near the actor's (PPO ratios near 1, some clipped)."""
    torch.manual_seed(seed + 1)
    with torch.no_grad():
        dist = actor.get_dist(td.select(*actor.in_keys))
        action = dist.sample()
        log_prob = dist.log_prob(action)
    td.set("action", action)
    td.set("action_log_prob", log_prob + 0.3 * torch.randn(log_prob.shape))
    return td


def batch_for(actor, shape=SHAPE, seed=0) -> TensorDict:
    return with_actions(transitions(shape, seed), actor, seed)

"""Random rollouts for the estimator tests: several trajectories per row, terminations,
truncations (done without terminated) and an unfinished last step."""

import torch
from tensordict import TensorDict
from torch import nn
from torchrl.modules import ValueOperator

from tests.advantages.reference import random_batch

OBS_DIM = 4


def rollout(shape=(3, 40), *, seed=0, p_done=0.1, p_truncated=0.05) -> TensorDict:
    """A ``[*B, T]`` tensordict of chained observations (``("next", "observation")[t]`` is
    ``observation[t+1]`` except after an episode end, where a reset follows)."""
    reward, done, terminated, _ = random_batch(shape, p_done=p_done, p_truncated=p_truncated, seed=seed)
    generator = torch.Generator().manual_seed(seed)
    states = torch.randn(*shape[:-1], shape[-1] + 1, OBS_DIM, generator=generator)
    next_observation = states[..., 1:, :].clone()
    ends = torch.as_tensor(done)
    next_observation[ends] = torch.randn(int(ends.sum()), OBS_DIM, generator=generator)
    as_entry = lambda a, dtype=torch.float32: torch.as_tensor(a, dtype=dtype).unsqueeze(-1)  # noqa: E731
    return TensorDict(
        {
            "observation": states[..., :-1, :],
            "next": {
                "observation": next_observation,
                "reward": as_entry(reward),
                "done": as_entry(done, torch.bool),
                "terminated": as_entry(terminated, torch.bool),
                "truncated": as_entry(done & ~terminated, torch.bool),
            },
        },
        list(shape),
    )


def critic(seed=0) -> ValueOperator:
    torch.manual_seed(seed)
    return ValueOperator(nn.Sequential(nn.Linear(OBS_DIM, 16), nn.Tanh(), nn.Linear(16, 1)), in_keys=["observation"])


def with_values(td: TensorDict, value_net: ValueOperator) -> TensorDict:
    """``td`` with ``state_value`` and ``("next", "state_value")`` filled in by ``value_net``."""
    td = td.clone()
    with torch.no_grad():
        td["state_value"] = value_net.module(td["observation"])
        td["next", "state_value"] = value_net.module(td["next", "observation"])
    return td

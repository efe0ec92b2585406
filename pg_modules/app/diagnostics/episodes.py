"""Whole episodes of a fixed stochastic policy, collected without training.

Example:
    >>> ep = Episodes(*(torch.arange(5.0),) * 4, torch.tensor([0, 1, 0, 0, 1]).bool(),
    ...               torch.ones(5).bool(), lengths=torch.tensor([2, 3]))
    >>> len(ep), ep.starts.tolist()
    (2, [0, 2])
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor
from torchrl.envs import ExplorationType, set_exploration_type

from pg_modules.modules import collection_policy

__all__ = ["Episodes", "collect_episodes", "time_major"]


@dataclass
class Episodes:
    """Whole episodes one after the other along the first dimension (``T`` steps in all).

    Args:
        observation, next_observation, action, reward: per step.
        done: each episode's last step (a termination or a truncation).
        terminated: the terminations.
        lengths: the episodes' lengths, in order.
    """

    observation: Tensor
    next_observation: Tensor
    action: Tensor
    reward: Tensor
    done: Tensor
    terminated: Tensor
    lengths: Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.long))

    @property
    def starts(self) -> Tensor:
        """The first step of each episode."""
        return torch.cumsum(self.lengths, 0) - self.lengths

    def __len__(self) -> int:
        return len(self.lengths)

    def select(self, episodes) -> Episodes:
        """The episodes of index ``episodes`` (in that order), concatenated.

        Example:
            >>> ep = Episodes(*(torch.arange(5.0),) * 4, torch.tensor([0, 1, 0, 0, 1]).bool(),
            ...               torch.ones(5).bool(), lengths=torch.tensor([2, 3]))
            >>> ep.select([1, 0]).reward.tolist()
            [2.0, 3.0, 4.0, 0.0, 1.0]
        """
        episodes = torch.as_tensor(episodes, dtype=torch.long)
        starts, lengths = self.starts[episodes], self.lengths[episodes]
        new_starts = torch.cumsum(lengths, 0) - lengths  # where each episode begins in the selection
        steps = torch.arange(int(lengths.sum())) + torch.repeat_interleave(starts - new_starts, lengths)
        return Episodes(
            self.observation[steps],
            self.next_observation[steps],
            self.action[steps],
            self.reward[steps],
            self.done[steps],
            self.terminated[steps],
            lengths.clone(),
        )


def time_major(x: Tensor) -> Tensor:
    """``[T]`` -> ``[1, T, 1]``: the layout of :mod:`pg_modules.advantages.functional` (time at ``-2``).

    Example:
        >>> time_major(torch.zeros(4)).shape
        torch.Size([1, 4, 1])
    """
    return x.reshape(1, -1, 1)


@torch.no_grad()
def collect_episodes(env, actor, episodes: int) -> Episodes:
    """``episodes`` whole episodes of ``actor``'s stochastic policy on the batched ``env``.

    Each of the ``N`` sub-envs plays ``ceil(episodes / N)`` episodes back to back (the first
    ones, whatever their length: taking the episodes that finish first would favour short
    ones); they are kept round-robin (the k-th episode of every env, then the (k+1)-th) up to
    ``episodes``.

    Args:
        env: a batched TorchRL env.
        actor: a stochastic policy (sampled as the trainer's collector samples it).
        episodes: how many episodes to keep.

    Returns:
        The :class:`Episodes`.

    Example:
        >>> from omegaconf import OmegaConf
        >>> from pg_modules.app.builders.envs import make_env
        >>> from pg_modules.app.builders.modules import build_actor
        >>> env = make_env(OmegaConf.create({"backend": "gym", "id": "CartPole-v1", "num_envs": 2}), seed=0)
        >>> net = OmegaConf.create({"name": "mlp", "hidden": [8], "activation": "tanh"})
        >>> actor = build_actor(net, OmegaConf.create({"name": "categorical"}), env.observation_spec, env.action_spec)
        >>> pool = collect_episodes(env, actor, 3)
        >>> len(pool), int(pool.done.sum()), pool.observation.shape[0] == int(pool.lengths.sum())
        (3, 3, True)
    """
    policy = collection_policy(actor)  # the trainer's sampler: the actor's own draws, leaner
    n_envs = int(env.batch_size[0]) if len(env.batch_size) else 1
    per_env = math.ceil(episodes / n_envs)
    steps: list[tuple[Tensor, ...]] = []
    finished = torch.zeros(n_envs, dtype=torch.long)
    td = env.reset()
    with set_exploration_type(ExplorationType.RANDOM):
        while bool((finished < per_env).any()):
            td = policy(td)
            td, next_td = env.step_and_maybe_reset(td)
            nxt = td.get("next")
            done = nxt.get("done").reshape(n_envs)
            steps.append(
                (
                    td.get("observation").clone(),
                    nxt.get("observation").clone(),
                    td.get("action").clone(),
                    nxt.get("reward").reshape(n_envs).clone(),
                    done.clone(),
                    nxt.get("terminated").reshape(n_envs).clone(),
                )
            )
            finished += done.long()
            td = next_td
    obs, next_obs, action, reward, done, terminated = (torch.stack(x, 1) for x in zip(*steps, strict=True))  # [N, S, ...]
    # every env's first per_env episodes, kept round-robin
    bounds = []
    for e in range(n_envs):
        ends = torch.nonzero(done[e]).flatten()[:per_env].tolist()
        bounds.append(list(zip([0] + [end + 1 for end in ends[:-1]], ends, strict=True)))
    order = [(e, *bounds[e][k]) for k in range(per_env) for e in range(n_envs)][:episodes]
    flat = [torch.arange(e * done.shape[1] + s, e * done.shape[1] + end + 1) for e, s, end in order]
    index = torch.cat(flat)

    def gather(x: Tensor) -> Tensor:
        return x.reshape(-1, *x.shape[2:])[index]

    return Episodes(
        gather(obs),
        gather(next_obs),
        gather(action),
        gather(reward).float(),
        gather(done).bool(),
        gather(terminated).bool(),
        torch.tensor([end - s + 1 for _, s, end in order], dtype=torch.long),
    )

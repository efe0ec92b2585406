"""The ``V(s)`` of the critic-based choices: a critic fitted on discounted Monte-Carlo returns, or a checkpoint's own.

Example:
    >>> FIT_BATCH
    4096
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from pg_modules.advantages.functional import discounted_return
from pg_modules.app.diagnostics.episodes import Episodes, time_major

__all__ = ["FIT_BATCH", "fit_value", "critic_value", "value_r2"]

#: :func:`fit_value`'s Adam steps take random minibatches of this many steps of larger data
FIT_BATCH = 4096


def _discounted_returns(pool: Episodes, gamma: float):
    return discounted_return(
        time_major(pool.reward), time_major(pool.done), gamma, terminated=time_major(pool.terminated)
    ).reshape(-1)


def fit_value(critic, pool: Episodes, gamma: float, *, steps: int, lr: float, seed: int = 0) -> tuple:
    """Fit ``critic`` by Adam on the discounted Monte-Carlo returns of ``pool``'s episodes, a fifth held out.

    The critic's output is scaled to the returns' mean and spread (``V = mean + std * out``); the
    steps are full-batch, or random minibatches of :data:`FIT_BATCH` steps of larger data.

    Args:
        critic: a ``V(s)`` module writing ``"state_value"``.
        pool: the regression episodes.
        gamma: the discount of the returns.
        steps: Adam steps.
        lr: Adam's learning rate.
        seed: of the minibatch draws.

    Returns:
        ``(value, r2)``: ``value`` maps ``[T, *obs]`` observations to ``[T]`` values, ``r2`` is the
        explained variance on the held-out episodes.

    Example:
        >>> from omegaconf import OmegaConf
        >>> from torchrl.data import Unbounded
        >>> from pg_modules.app.builders.modules import build_critic
        >>> critic = build_critic(OmegaConf.create({"name": "mlp", "hidden": [8], "activation": "tanh"}), Unbounded((1,)))
        >>> obs = torch.arange(10.0).reshape(10, 1)
        >>> pool = Episodes(obs, obs, torch.zeros(10), torch.ones(10), torch.ones(10).bool(), torch.ones(10).bool(),
        ...                 torch.ones(10, dtype=torch.long))
        >>> value, r2 = fit_value(critic, pool, 0.9, steps=5, lr=1e-2)
        >>> value(obs).shape
        torch.Size([10])
    """
    target = _discounted_returns(pool, gamma)
    held = max(1, len(pool) // 5)
    split = int(pool.lengths[: len(pool) - held].sum())
    offset, scale = float(target[:split].mean()), float(target[:split].std()) if split > 1 else 1.0
    scale = scale if scale > 1e-8 else 1.0
    raw = critic_value(critic)

    def value(observation):
        return offset + scale * raw(observation)

    params = [p for p in critic.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(params, lr=lr)
    x, y = pool.observation[:split], (target[:split] - offset) / scale
    generator = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        if split > FIT_BATCH:  # a random minibatch of the regression data
            rows = torch.randint(split, (FIT_BATCH,), generator=generator)
            loss = (raw(x[rows]) - y[rows]).pow(2).mean()
        else:
            loss = (raw(x) - y).pow(2).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        test_x, test_y = pool.observation[split:], target[split:]
        residual = (value(test_x) - test_y).pow(2).mean()
        r2 = float(1 - residual / test_y.var(correction=0).clamp_min(1e-12)) if len(test_y) > 1 else float("nan")
    return value, r2


def critic_value(critic):
    """The ``value`` function (see :func:`fit_value`) of a critic's output, as it is.

    Example:
        >>> from omegaconf import OmegaConf
        >>> from torchrl.data import Unbounded
        >>> from pg_modules.app.builders.modules import build_critic
        >>> critic = build_critic(OmegaConf.create({"name": "mlp", "hidden": [8], "activation": "tanh"}), Unbounded((1,)))
        >>> critic_value(critic)(torch.zeros(5, 1)).shape
        torch.Size([5])
    """
    in_key, out_key = critic.in_keys[0], critic.out_keys[0]

    def value(observation):
        return critic(TensorDict({in_key: observation}, batch_size=[observation.shape[0]])).get(out_key).reshape(-1)

    return value


def value_r2(value, pool: Episodes, gamma: float) -> float:
    """The explained variance of ``value`` on ``pool``'s discounted returns."""
    with torch.no_grad():
        target = _discounted_returns(pool, gamma)
        residual = (value(pool.observation) - target).pow(2).mean()
        return float(1 - residual / target.var(correction=0).clamp_min(1e-12))

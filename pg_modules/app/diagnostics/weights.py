"""The rows of the table: each a way of weighting ``grad log pi(a_t|s_t)``, and its per-step weights ``w_t``.

The weights are our own pure functions of :mod:`pg_modules.advantages.functional` on the concatenated episodes.

Example:
    >>> [row.key for row in choices(lambdas=[0.9], nstep=3)][-2:]
    ['nstep_3', 'gae_0.9']
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from pg_modules.advantages.functional import (
    discounted_return,
    generalized_advantage_estimate,
    masked_mean,
    nstep_advantage_estimate,
    td0_advantage_estimate,
)
from pg_modules.app.diagnostics.episodes import Episodes, time_major

__all__ = ["AdvantageChoice", "CHOICES", "choices", "choice_weights"]


@dataclass(frozen=True)
class AdvantageChoice:
    """One way of weighting ``grad log pi(a_t|s_t)`` (a row of the table).

    Args:
        key: its name in the CSV.
        label: its name in the table.
        family: ``"mc"`` (Monte-Carlo weights), ``"baseline"`` (a return minus a baseline) or
            ``"bootstrap"`` (bootstrapped from a learned ``V``).
        unbiased: unbiased for the gradient of the undiscounted objective.
    """

    key: str
    label: str
    family: str
    unbiased: bool


def choices(lambdas=(0.9, 0.95, 0.99), nstep: int = 5) -> list[AdvantageChoice]:
    """The rows of the table, in order, for the GAE ``lambdas`` and the ``nstep`` of a run.

    Example:
        >>> [c.key for c in choices(lambdas=[0.9], nstep=3)]  # doctest: +NORMALIZE_WHITESPACE
        ['total_return', 'reward_to_go', 'discounted_rtg', 'batch_mean_baseline', 'value_baseline',
         'td0', 'nstep_3', 'gae_0.9']
    """
    rows = [
        AdvantageChoice("total_return", "total return G (gamma 1)", "mc", True),
        AdvantageChoice("reward_to_go", "reward-to-go G_t (gamma 1)", "mc", True),
        AdvantageChoice("discounted_rtg", "discounted reward-to-go G_t^gamma", "mc", False),
        AdvantageChoice("batch_mean_baseline", "G_t^gamma - batch mean", "baseline", False),
        AdvantageChoice("value_baseline", "G_t^gamma - V(s_t)", "baseline", False),
        AdvantageChoice("td0", "TD(0): r + gamma V(s') - V(s)", "bootstrap", False),
        AdvantageChoice(f"nstep_{nstep}", f"{nstep}-step advantage", "bootstrap", False),
    ]
    rows += [AdvantageChoice(f"gae_{float(lam):g}", f"GAE lambda {float(lam):g}", "bootstrap", False) for lam in lambdas]
    return rows


#: the rows of the default config (``lambdas: [0.9, 0.95, 0.99]``, ``nstep: 5``)
CHOICES = choices()


def choice_weights(
    pool: Episodes,
    rows: list[AdvantageChoice],
    *,
    gamma: float,
    lambdas,
    nstep: int,
    value=None,
    batch_episodes: int | None = None,
) -> Tensor:
    """Per-step weights of every choice on ``pool``'s episodes.

    Args:
        pool: the episodes.
        rows: the choices (see :func:`choices`).
        gamma: the discount of the discounted choices.
        lambdas: the GAE lambdas.
        nstep: the n of the n-step advantage.
        value: ``V``, a function of a ``[T, *obs]`` observation tensor returning ``[T]``
            (``None``: zero, for the choices that need none).
        batch_episodes: the batch-mean baseline is the mean discounted reward-to-go over the steps of
            each consecutive group of that many episodes (default: the whole pool), as
            :class:`~pg_modules.advantages.MonteCarloReturn`'s ``batch_mean`` over a batch.

    Returns:
        ``[len(rows), T]``.

    Example:
        >>> pool = Episodes(torch.zeros(3, 1), torch.zeros(3, 1), torch.zeros(3), torch.ones(3),
        ...                 torch.tensor([False, True, True]), torch.tensor([False, True, True]), torch.tensor([2, 1]))
        >>> w = choice_weights(pool, choices(lambdas=[], nstep=1)[:4], gamma=0.5, lambdas=[], nstep=1)
        >>> w[:3].tolist()  # total return, reward-to-go, discounted reward-to-go
        [[2.0, 2.0, 1.0], [2.0, 1.0, 1.0], [1.5, 1.0, 1.0]]
        >>> [round(x, 3) for x in w[3].tolist()]  # minus the batch mean, 3.5 / 3
        [0.333, -0.167, -0.167]
    """
    r, done, term = time_major(pool.reward), time_major(pool.done), time_major(pool.terminated)
    returns = {
        "total": discounted_return(r, done, 1.0, terminated=term, reward_to_go=False),
        "rtg": discounted_return(r, done, 1.0, terminated=term),
        "disc": discounted_return(r, done, gamma, terminated=term),
    }
    if value is None:
        v = v_next = torch.zeros_like(r)
    else:
        with torch.no_grad():
            v, v_next = time_major(value(pool.observation)), time_major(value(pool.next_observation))
    weights = []
    for row in rows:
        key = row.key
        if key == "total_return":
            w = returns["total"]
        elif key == "reward_to_go":
            w = returns["rtg"]
        elif key == "discounted_rtg":
            w = returns["disc"]
        elif key == "batch_mean_baseline":
            w = returns["disc"].clone()
            group = batch_episodes or len(pool)
            ends = torch.cumsum(pool.lengths, 0)
            for first in range(0, len(pool), group):
                lo = int(ends[first - 1]) if first else 0
                hi = int(ends[min(first + group, len(pool)) - 1])
                w[:, lo:hi] = w[:, lo:hi] - masked_mean(returns["disc"][:, lo:hi])
        elif key == "value_baseline":
            w = returns["disc"] - v
        elif key == "td0":
            w = td0_advantage_estimate(gamma, v, v_next, r, done, term)
        elif key.startswith("nstep_"):
            w = nstep_advantage_estimate(gamma, nstep, v, v_next, r, done, term)
        elif key.startswith("gae_"):
            w = generalized_advantage_estimate(gamma, float(key[4:]), v, v_next, r, done, term)[0]
        else:  # pragma: no cover - choices() makes only the keys above
            raise ValueError(f"unknown choice {key!r}")
        weights.append(w.reshape(-1))
    return torch.stack(weights)

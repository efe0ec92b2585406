"""``algo=a2c``: batched advantage actor-critic, one update per n-step batch, :class:`~pg_modules.objectives.A2CLoss`.

Example:
    >>> A2C.critic_kind(None, "continuous"), A2C.batch_mode, A2C.epochs
    ('state_value', None, False)
"""

from __future__ import annotations

from pg_modules.app.algorithms.base import (
    ESTIMATOR_FIELDS,
    LOSS_FIELDS,
    Algorithm,
    loss_coefficients,
    make_estimator,
    nstep_within_rollout,
)
from pg_modules.objectives.a2c import A2CLoss

__all__ = ["A2C", "a2c_loss"]


def a2c_loss(cfg, actor, critic) -> A2CLoss:
    """The :class:`~pg_modules.objectives.A2CLoss` of an ``algo`` config, with its ``algo.estimator``."""
    loss = A2CLoss(actor, critic, **loss_coefficients(cfg))
    loss.make_value_estimator(make_estimator(cfg, critic))
    return loss


A2C = Algorithm(
    "a2c",
    fields=(*LOSS_FIELDS, *ESTIMATOR_FIELDS),
    loss=a2c_loss,
    rules=(nstep_within_rollout,),
)

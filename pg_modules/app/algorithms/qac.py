"""``algo=qac``: Q actor-critic, a critic Q(s, a) trained with the SARSA TD error and an actor weighted by
Q(s, a), :class:`~pg_modules.objectives.QActorCriticLoss`.

Example:
    >>> QAC.critic_kind(None, "discrete"), QAC.critic_kind(None, "continuous")
    ('action_value', 'state_action_value')
"""

from __future__ import annotations

from pg_modules.app.algorithms.base import LOSS_FIELDS, Algorithm, loss_coefficients
from pg_modules.objectives.qac import QActorCriticLoss

__all__ = ["QAC"]


def qac_loss(cfg, actor, critic) -> QActorCriticLoss:
    """The :class:`~pg_modules.objectives.QActorCriticLoss` of an ``algo=qac`` config (its own SARSA target)."""
    return QActorCriticLoss(actor, critic, gamma=cfg.gamma, **loss_coefficients(cfg))


QAC = Algorithm(
    "qac",
    fields=LOSS_FIELDS,
    loss=qac_loss,
    critic=lambda cfg, action_space: "action_value" if action_space == "discrete" else "state_action_value",
)

"""``algo=reinforce``: Monte-Carlo policy gradient on whole episodes, :class:`~pg_modules.objectives.ReinforceLoss`.

Example:
    >>> from omegaconf import OmegaConf
    >>> REINFORCE.critic_kind(OmegaConf.create({"baseline": "none"}), "discrete") is None
    True
    >>> REINFORCE.critic_kind(OmegaConf.create({"baseline": "value"}), "discrete"), REINFORCE.batch_mode
    ('state_value', 'episodes')
"""

from __future__ import annotations

from pg_modules.advantages import BASELINES, MonteCarloReturn
from pg_modules.app.algorithms.base import LOSS_FIELDS, Algorithm, loss_coefficients
from pg_modules.app.config.fields import Bool, Choice, Real
from pg_modules.objectives.reinforce import ReinforceLoss

__all__ = ["REINFORCE", "RETURN_TYPES"]

#: ``algo.return_type``: weight each step by the episode's total return or by its reward-to-go
RETURN_TYPES = ("total", "reward_to_go")


def reinforce_loss(cfg, actor, critic=None) -> ReinforceLoss:
    """The :class:`~pg_modules.objectives.ReinforceLoss` of an ``algo=reinforce`` config, with its Monte-Carlo return."""
    loss = ReinforceLoss(actor, critic, **loss_coefficients(cfg))
    loss.make_value_estimator(
        MonteCarloReturn,
        gamma=cfg.gamma,
        reward_to_go=cfg.return_type == "reward_to_go",
        reset_on_reward=cfg.reset_on_reward,
        baseline=cfg.baseline,
        running_mean_decay=cfg.running_mean_decay,
        standardize=cfg.standardize,
    )
    return loss


REINFORCE = Algorithm(
    "reinforce",
    fields=(
        *LOSS_FIELDS,
        Choice("return_type", RETURN_TYPES),
        Bool("reset_on_reward"),
        Choice("baseline", BASELINES),
        Real("running_mean_decay", 0.0, 1.0, high_open=True),
        Bool("standardize"),
    ),
    loss=reinforce_loss,
    critic=lambda cfg, action_space: "state_value" if cfg.baseline == "value" else None,
    batch_mode="episodes",
    batch_mode_reason="needs whole episodes: use collector.mode=episodes",
)

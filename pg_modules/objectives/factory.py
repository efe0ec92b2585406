"""Loss modules from the ``algo`` config (the one place that maps algorithm names to losses).

Example:
    >>> from omegaconf import OmegaConf
    >>> cfg = OmegaConf.create({"name": "reinforce", "baseline": "none"})
    >>> needs_critic(cfg)
    False
"""

from __future__ import annotations

from pg_modules.advantages import MonteCarloReturn
from pg_modules.objectives.reinforce import ReinforceLoss

__all__ = ["ALGOS", "RETURN_TYPES", "needs_critic", "build_loss"]

ALGOS = ("reinforce",)
#: ``algo.return_type``: weight each step by the episode's total return or by its reward-to-go
RETURN_TYPES = ("total", "reward_to_go")


def needs_critic(cfg) -> bool:
    """Whether the algorithm config asks for a learned ``V(s)``."""
    return cfg.name == "reinforce" and cfg.baseline == "value"


def build_loss(cfg, actor, critic=None):
    """The loss for ``cfg.name``, with its value estimator configured from ``cfg``."""
    if cfg.name != "reinforce":
        raise ValueError(f"algo.name must be one of {ALGOS}, got {cfg.name!r}")
    loss = ReinforceLoss(
        actor,
        critic,
        entropy_coeff=cfg.entropy_coeff,
        critic_coeff=cfg.critic_coeff,
        loss_critic_type=cfg.loss_critic_type,
    )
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

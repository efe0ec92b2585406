"""``algo=ppo``: PPO with the clipped surrogate, :class:`~pg_modules.objectives.ClipPPOLoss`: the batch's advantage
is computed once, then ``algo.epochs`` passes over minibatches drawn without replacement.

Example:
    >>> PPO.epochs, PPO.batch_mode, PPO.critic_kind(None, "discrete")
    (True, 'steps', 'state_value')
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
from pg_modules.app.config.fields import Bool, Int, Real, fail
from pg_modules.objectives.ppo import ClipPPOLoss

__all__ = ["PPO"]


def ppo_loss(cfg, actor, critic) -> ClipPPOLoss:
    """The :class:`~pg_modules.objectives.ClipPPOLoss` of an ``algo=ppo`` config, with its ``algo.estimator``."""
    loss = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=cfg.clip_epsilon,
        clip_value=cfg.clip_value,
        normalize_advantage=cfg.normalize_advantage,
        **loss_coefficients(cfg),
    )
    loss.make_value_estimator(make_estimator(cfg, critic))
    return loss


def _minibatch_fits(cfg) -> None:
    """algo.minibatch_size: at most the frames of one batch."""
    from pg_modules.app.trainers.collectors import frames_per_batch

    batch = frames_per_batch(cfg.collector, cfg.env.num_envs * cfg.collector.steps_per_env)
    if cfg.algo.minibatch_size > batch:
        workers = " x collector.workers" if batch != cfg.env.num_envs * cfg.collector.steps_per_env else ""
        fail(
            "algo.minibatch_size",
            cfg.algo.minibatch_size,
            f"must be at most the batch, env.num_envs x collector.steps_per_env{workers} = {batch}",
        )


PPO = Algorithm(
    "ppo",
    fields=(
        *LOSS_FIELDS,
        *ESTIMATOR_FIELDS,
        Real("clip_epsilon", 0.0, 1.0, low_open=True, high_open=True),
        Real("clip_value", 0.0, low_open=True, optional=True),
        Bool("normalize_advantage"),
        Int("epochs", 1),
        Int("minibatch_size", 1),
    ),
    loss=ppo_loss,
    rules=(_minibatch_fits, nstep_within_rollout),
    epochs=True,
    batch_mode="steps",
    batch_mode_reason="draws minibatches from fixed-size rollouts: use collector.mode=steps",
)

"""The algorithm table: ``algo`` config -> critic kind, loss module and value estimator.

It is the one place that knows which loss, critic and estimator each ``algo=`` name
uses; :func:`build_model` turns the ``network`` / ``head`` configs into the actor and
critic (through :mod:`pg_modules.app.builders.modules`, the one builder of heads and critics).

Example:
    >>> from omegaconf import OmegaConf
    >>> cfg = OmegaConf.create({"name": "reinforce", "baseline": "none"})
    >>> critic_kind(cfg, "discrete") is None
    True
    >>> critic_kind(OmegaConf.create({"name": "qac"}), "discrete")
    'action_value'
"""

from __future__ import annotations

import torch

from pg_modules.advantages import (
    CRITIC_TARGETS,
    GAE,
    TD0,
    TD1,
    MonteCarloReturn,
    NStep,
    TDLambda,
)  # CRITIC_TARGETS: algo.critic_target
from pg_modules.app.builders.modules import build_actor, build_actor_critic, build_critic, build_deterministic_actor
from pg_modules.modules.precision import resolve_precision
from pg_modules.objectives.a2c import A2CLoss
from pg_modules.objectives.dpg import DPGLoss
from pg_modules.objectives.ppo import ClipPPOLoss
from pg_modules.objectives.qac import QActorCriticLoss
from pg_modules.objectives.reinforce import ReinforceLoss

__all__ = [
    "EPOCH_ALGOS",
    "OFF_POLICY_ALGOS",
    "ALGOS",
    "ESTIMATORS",
    "RETURN_TYPES",
    "CRITIC_TARGETS",
    "critic_kind",
    "build_model",
    "build_loss",
]

ALGOS = ("reinforce", "a2c", "online_ac", "qac", "ppo", "ddpg")
#: algorithms trained from a replay buffer (:class:`~pg_modules.app.trainers.OffPolicyTrainer`),
#: with a deterministic actor and a Q(s, a) critic; the others are on-policy
OFF_POLICY_ALGOS = ("ddpg",)
#: algorithms that take ``epochs`` passes over minibatches of each batch (``algo.epochs``,
#: ``algo.minibatch_size``); the others take one gradient step on the whole batch
EPOCH_ALGOS = ("ppo",)
#: ``algo.return_type``: weight each step by the episode's total return or by its reward-to-go
RETURN_TYPES = ("total", "reward_to_go")
#: ``algo.estimator`` of the advantage actor-critics (a2c, online_ac, ppo)
ESTIMATORS = {"td0": TD0, "td1": TD1, "td_lambda": TDLambda, "gae": GAE, "nstep": NStep, "mc": MonteCarloReturn}


def critic_kind(cfg, action_space: str) -> str | None:
    """Which critic ``algo`` trains: ``state_value`` V(s), ``action_value`` Q(s, .) (discrete
    actions), ``state_action_value`` Q(s, a) (continuous), or ``None``."""
    if cfg.name == "reinforce":
        return "state_value" if cfg.baseline == "value" else None
    if cfg.name == "qac":
        return "action_value" if action_space == "discrete" else "state_action_value"
    if cfg.name in OFF_POLICY_ALGOS:
        return "state_action_value"
    return "state_value"


def build_model(cfg, env, device: torch.device | str = "cpu", precision: torch.dtype | None = None):
    """``(actor, critic)`` for a run config on a (batched) env; the critic may be ``None``.
    The networks compute in ``precision``, by default :func:`model_precision`'s. The builders get
    ``env.full_action_spec``, whose shape is the env's batch shape: an action's own shape is then
    known (a ``Box`` of shape ``(2, 2)`` is refused by name rather than read as two envs)."""
    action_spec = env.full_action_spec
    kind = critic_kind(cfg.algo, cfg.env.action_space)
    precision = model_precision(cfg, device) if precision is None else precision
    if cfg.algo.name in OFF_POLICY_ALGOS:  # DPG: mu(s) bounded to the action spec, and Q(s, a)
        observation_spec = env.observation_spec
        assert kind is not None  # critic_kind: Q(s, a) for every off-policy algo
        actor = build_deterministic_actor(cfg.network, observation_spec, action_spec, precision=precision)
        critic = build_critic(cfg.network, observation_spec, kind=kind, action_spec=action_spec, precision=precision)
        return actor, critic
    if kind is None:
        return build_actor(cfg.network, cfg.head, env.observation_spec, action_spec, precision=precision), None
    return build_actor_critic(cfg.network, cfg.head, env.observation_spec, action_spec, critic_kind=kind, precision=precision)


def model_precision(cfg, device: torch.device | str = "cpu") -> torch.dtype:
    """The dtype a run's networks compute in: ``cfg.precision`` on ``device`` for
    ``cfg.network.name`` (see :func:`~pg_modules.modules.precision.resolve_precision`)."""
    return resolve_precision(cfg.get("precision", "float32"), device, network=cfg.network.name)


def build_loss(cfg, actor, critic=None):
    """The loss for ``cfg.name`` (an ``algo`` config), with its value estimator configured."""
    if cfg.name not in ALGOS:
        raise ValueError(f"algo.name must be one of {ALGOS}, got {cfg.name!r}")
    if cfg.name == "ddpg":
        loss = DPGLoss(actor, critic, loss_function=cfg.loss_function, delay_actor=cfg.delay_actor, delay_value=cfg.delay_value)
        return loss.make_value_estimator(gamma=cfg.gamma)  # TD(0): r + gamma (1 - terminated) Q'(s', mu'(s'))
    if cfg.name == "reinforce":
        loss = ReinforceLoss(
            actor,
            critic,
            loss_critic_type=cfg.loss_critic_type,
            entropy_coeff=cfg.entropy_coeff,
            critic_coeff=cfg.critic_coeff,
            separate_losses=cfg.separate_losses,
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
    common = dict(
        entropy_coeff=cfg.entropy_coeff,
        critic_coeff=cfg.critic_coeff,
        loss_critic_type=cfg.loss_critic_type,
        separate_losses=cfg.separate_losses,
    )
    if cfg.name == "qac":
        return QActorCriticLoss(actor, critic, gamma=cfg.gamma, **common)
    if cfg.name == "ppo":
        loss = ClipPPOLoss(
            actor,
            critic,
            clip_epsilon=cfg.clip_epsilon,
            clip_value=cfg.clip_value,
            normalize_advantage=cfg.normalize_advantage,
            **common,
        )
    else:
        loss = A2CLoss(actor, critic, **common)
    loss.make_value_estimator(_estimator(cfg, critic))
    return loss


def _estimator(cfg, critic):
    estimator = ESTIMATORS[cfg.estimator]
    if estimator is MonteCarloReturn:
        return MonteCarloReturn(gamma=cfg.gamma, baseline="value", value_network=critic)
    hyperparams = {"gamma": cfg.gamma, "value_network": critic, "critic_target": cfg.critic_target}
    if estimator in (GAE, TDLambda):
        hyperparams["lmbda"] = cfg.lmbda
    if estimator is NStep:
        hyperparams["n"] = cfg.nstep
    return estimator(**hyperparams)

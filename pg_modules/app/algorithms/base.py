"""What an ``algo=`` option is (:class:`Algorithm`), and the parts several algorithms share.

Example:
    >>> from omegaconf import OmegaConf
    >>> algo = Algorithm("toy", fields=(GAMMA,), loss=lambda cfg, actor, critic: None, batch_mode="steps")
    >>> algo.schema.keys(), algo.off_policy, algo.critic_kind(OmegaConf.create({}), "discrete")
    (('gamma',), False, 'state_value')
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from pg_modules.advantages import CRITIC_TARGETS, GAE, TD0, TD1, MonteCarloReturn, NStep, TDLambda
from pg_modules.app.builders.modules import build_actor, build_actor_critic
from pg_modules.app.config.fields import Bool, Choice, Field, Int, Real, Rule, Schema, fail
from pg_modules.objectives.base import LOSS_CRITIC_TYPES

__all__ = [
    "Algorithm",
    "BATCH_MODE",
    "LOSS_TYPES",
    "ESTIMATORS",
    "GAMMA",
    "LOSS_FIELDS",
    "ESTIMATOR_FIELDS",
    "loss_coefficients",
    "make_estimator",
    "nstep_within_rollout",
    "stochastic_model",
]

#: ``algo.loss_critic_type`` (``algo.loss_function`` of DDPG): the critic's regression loss, the losses' own list
LOSS_TYPES = LOSS_CRITIC_TYPES
#: ``algo.estimator`` of the advantage actor-critics (a2c, online_ac, ppo)
ESTIMATORS = {"td0": TD0, "td1": TD1, "td_lambda": TDLambda, "gae": GAE, "nstep": NStep, "mc": MonteCarloReturn}

GAMMA = Real("gamma", 0.0, 1.0)
#: the on-policy losses' common keys
LOSS_FIELDS = (
    GAMMA,
    Real("entropy_coeff", 0.0),
    Real("critic_coeff", 0.0),
    Choice("loss_critic_type", LOSS_TYPES),
    Bool("separate_losses"),
)
#: the advantage actor-critics' estimator keys
ESTIMATOR_FIELDS = (
    Choice("estimator", tuple(ESTIMATORS)),
    Real("lmbda", 0.0, 1.0),
    Int("nstep", 1),
    Choice("critic_target", CRITIC_TARGETS),
)


def _batch_mode_placeholder(cfg) -> None:
    raise TypeError("BATCH_MODE marks a place in Algorithm.rules; the Algorithm puts its collector.mode check there")


#: in :attr:`Algorithm.rules`, where the ``collector.mode`` check of ``batch_mode`` runs (first where absent)
BATCH_MODE: Rule = _batch_mode_placeholder

#: ``(algo_cfg, action_space) -> critic kind``: see :attr:`Algorithm.critic`
CriticKind = Callable[..., "str | None"]


@dataclass(frozen=True)
class Algorithm:
    """One ``algo=`` option: the schema of its ``algo`` block, how it builds its networks and loss, and its traits.

    Args:
        name: its ``algo.name``, as in ``conf/algo/<name>.yaml``.
        fields: the keys of its ``algo`` block besides ``name`` (:class:`~pg_modules.app.config.Field`).
        loss: ``(algo_cfg, actor, critic) -> loss``, the loss module with its value estimator configured.
        rules: cross-field rules, functions of the whole config that raise
            :class:`~pg_modules.app.config.ConfigError`; :data:`BATCH_MODE` marks where the
            ``collector.mode`` check runs (first where absent).
        critic: the critic it trains: ``"state_value"`` V(s), ``"action_value"`` Q(s, .),
            ``"state_action_value"`` Q(s, a), ``None``, or ``(algo_cfg, action_space) -> one of those``.
        model: ``(cfg, env, critic_kind, precision) -> (actor, critic)``; by default :func:`stochastic_model`.
        off_policy: trained from a replay buffer by the off-policy trainer, else on-policy batches.
        epochs: ``algo.epochs`` passes over minibatches of ``algo.minibatch_size`` per batch, else one
            gradient step on the whole batch.
        batch_mode: the ``collector.mode`` it needs (``"episodes"``, ``"steps"``; ``None``: either).
        batch_mode_reason: the end of the message refusing another mode, after ``algo=<name>``.

    Example:
        >>> from pg_modules.app.algorithms import ALGORITHMS
        >>> [name for name, algorithm in ALGORITHMS.items() if algorithm.epochs or algorithm.off_policy]
        ['ppo', 'ddpg']
    """

    name: str
    fields: tuple[Field, ...]
    loss: Callable
    rules: tuple[Rule, ...] = ()
    critic: str | None | CriticKind = "state_value"
    model: Callable | None = None
    off_policy: bool = False
    epochs: bool = False
    batch_mode: str | None = None
    batch_mode_reason: str = ""
    #: the schema of the ``algo`` block: :attr:`fields`, then :attr:`rules`
    schema: Schema = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        rules = self.rules
        if self.batch_mode is not None:
            rules = rules if BATCH_MODE in rules else (BATCH_MODE, *rules)
            rules = tuple(self._check_batch_mode if rule is BATCH_MODE else rule for rule in rules)
        object.__setattr__(self, "schema", Schema("algo", self.fields, rules))

    def _check_batch_mode(self, cfg) -> None:
        if cfg.collector.mode != self.batch_mode:
            fail("collector.mode", cfg.collector.mode, f"algo={self.name} {self.batch_mode_reason}")

    def critic_kind(self, cfg, action_space: str) -> str | None:
        """The critic it trains for an ``algo`` config on ``action_space`` (``"discrete"`` or ``"continuous"``)."""
        return self.critic(cfg, action_space) if callable(self.critic) else self.critic

    def build_model(self, cfg, env, precision: torch.dtype | None = None):
        """``(actor, critic)`` for a run config on a (batched) env; the critic may be ``None``."""
        build = self.model or stochastic_model
        return build(cfg, env, self.critic_kind(cfg.algo, cfg.env.action_space), precision)

    def build_loss(self, cfg, actor, critic=None):
        """The loss for an ``algo`` config, with its value estimator configured."""
        return self.loss(cfg, actor, critic)


def stochastic_model(cfg, env, critic_kind: str | None, precision: torch.dtype | None = None):
    """A stochastic actor of the ``head`` config and, unless ``critic_kind`` is ``None``, its critic
    (sharing a trunk with ``network.shared_trunk``). The builders get ``env.full_action_spec``, whose
    shape is the env's batch shape: an action's own shape is then known (a ``Box`` of shape ``(2, 2)``
    is refused by name rather than read as two envs)."""
    action_spec = env.full_action_spec
    if critic_kind is None:
        return build_actor(cfg.network, cfg.head, env.observation_spec, action_spec, precision=precision), None
    return build_actor_critic(
        cfg.network, cfg.head, env.observation_spec, action_spec, critic_kind=critic_kind, precision=precision
    )


def loss_coefficients(cfg) -> dict:
    """The on-policy losses' common keyword arguments of an ``algo`` config (:data:`LOSS_FIELDS` less ``gamma``)."""
    return dict(
        entropy_coeff=cfg.entropy_coeff,
        critic_coeff=cfg.critic_coeff,
        loss_critic_type=cfg.loss_critic_type,
        separate_losses=cfg.separate_losses,
    )


def make_estimator(cfg, critic):
    """The value estimator ``algo.estimator`` (:data:`ESTIMATORS`) of an ``algo`` config, bootstrapping from ``critic``."""
    estimator = ESTIMATORS[cfg.estimator]
    if estimator is MonteCarloReturn:
        return MonteCarloReturn(gamma=cfg.gamma, baseline="value", value_network=critic)
    hyperparams = {"gamma": cfg.gamma, "value_network": critic, "critic_target": cfg.critic_target}
    if estimator in (GAE, TDLambda):
        hyperparams["lmbda"] = cfg.lmbda
    if estimator is NStep:
        hyperparams["n"] = cfg.nstep
    return estimator(**hyperparams)


def nstep_within_rollout(cfg) -> None:
    """estimator=nstep: the n steps fit in a rollout (beyond it the return bootstraps early)."""
    if cfg.algo.estimator == "nstep" and cfg.collector.mode == "steps" and cfg.algo.nstep > cfg.collector.steps_per_env:
        fail(
            "algo.nstep",
            cfg.algo.nstep,
            f"must be at most collector.steps_per_env = {cfg.collector.steps_per_env} (a rollout cuts longer returns short)",
        )

"""What every pg_modules loss shares: construction, key forwarding, estimators, critic loss, names.

Output names. Each loss writes the names of TorchRL's class of the same name, so that
code written for ``torchrl.objectives`` runs unchanged; :data:`LOSS_NAMES` is the table:

====================  ==================  ==================  ================  =========================
loss                  policy term         critic term         entropy term      TorchRL's class
====================  ==================  ==================  ================  =========================
``ReinforceLoss``     ``loss_actor``      ``loss_value``      ``loss_entropy``  same names (the entropy
                                                                                term is ours: TorchRL's
                                                                                ReinforceLoss has none)
``A2CLoss``           ``loss_objective``  ``loss_critic``     ``loss_entropy``  same names
``PPOLoss``,          ``loss_objective``  ``loss_critic``     ``loss_entropy``  same names
``ClipPPOLoss``
``QActorCriticLoss``  ``loss_objective``  ``loss_critic``     ``loss_entropy``  none (ours alone): the
                                                                                names of TorchRL's other
                                                                                actor-critics (A2C, PPO)
``DPGLoss``           ``loss_actor``      ``loss_value``      none              ``DDPGLoss``: same names
(``DDPGLoss``)
====================  ==================  ==================  ================  =========================

The policy term is ``-log pi(a|s) * A`` (``-ratio * A``, clipped, for PPO; ``A = Q(s, a)``
for QAC), the critic term a regression of the critic on its target, the entropy term
``-c * H(pi(.|s))``. Every ``loss_*`` entry is reduced with ``reduction`` (``"none"``
keeps the batch shape) and carries gradient; the other entries (``entropy``,
``clip_fraction``, ``ESS`` ...) are detached metrics, the same ones TorchRL writes. The
total loss to minimise is the sum of the ``loss_*`` entries (:func:`total_loss`).

Example:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> total_loss(TensorDict({"loss_objective": torch.tensor(1.0), "loss_critic": torch.tensor(2.0),
    ...                        "entropy": torch.tensor(5.0)}, []))
    tensor(3.)
    >>> LOSS_NAMES["ReinforceLoss"]["critic"]
    'loss_value'
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Mapping
from contextlib import nullcontext
from dataclasses import dataclass
from typing import cast

import torch
from tensordict import TensorDictBase, TensorDictParams, is_tensor_collection, unravel_key
from tensordict.nn import (
    CompositeDistribution,
    ProbabilisticTensorDictModule,
    TensorDictModule,
    TensorDictSequential,
    composite_lp_aggregate,
    set_composite_lp_aggregate,
    set_skip_existing,
)
from tensordict.utils import NestedKey
from torch.compiler import is_dynamo_compiling
from torchrl.modules.distributions.utils import composite_entropy, has_analytic_entropy, sample_and_log_prob
from torchrl.objectives import LossModule
from torchrl.objectives.utils import (
    _GAMMA_LMBDA_DEPREC_ERROR,
    ValueEstimators,
    default_value_kwargs,
    distance_loss,
    get_value_estimator_entry,
)
from torchrl.objectives.value import ValueEstimatorBase

import pg_modules.advantages as advantages
from pg_modules.advantages import MonteCarloReturn
from pg_modules.advantages.temporal_difference import REUSE_NEXT_STATE_FEATURES, _Estimator, _same_parameters
from pg_modules.modules.collection import is_lean_categorical
from pg_modules.utils import shared_value_head, tensor_module, with_params

__all__ = [
    "PolicyGradientLoss",
    "SampleLogProbDefault",
    "PolicyGradientKeys",
    "total_loss",
    "estimator_class",
    "check_entropy_coeff",
    "key_list",
    "sum_heads",
    "LOSS_PREFIX",
    "LOSS_NAMES",
    "OUR_ESTIMATORS",
    "REDUCTIONS",
]

LOSS_PREFIX = "loss_"
REDUCTIONS = ("none", "mean", "sum")
LOSS_CRITIC_TYPES = ("l1", "l2", "smooth_l1")

_TORCHRL_PG_NAMES = {"actor": "loss_objective", "critic": "loss_critic", "entropy": "loss_entropy"}
#: loss class -> output name of its policy, critic and entropy terms (see the module docstring)
LOSS_NAMES = {
    "ReinforceLoss": {"actor": "loss_actor", "critic": "loss_value", "entropy": "loss_entropy"},
    "A2CLoss": _TORCHRL_PG_NAMES,
    "PPOLoss": _TORCHRL_PG_NAMES,
    "ClipPPOLoss": _TORCHRL_PG_NAMES,
    "QActorCriticLoss": _TORCHRL_PG_NAMES,
    # the DPG actor loss is -Q(s, mu(s)): no entropy term
    "DPGLoss": {"actor": "loss_actor", "critic": "loss_value"},
}
LOSS_NAMES["DDPGLoss"] = LOSS_NAMES["DPGLoss"]  # TorchRL's name of the same class

#: ValueEstimators member -> our class of that name. MAGAE and VTrace have none in
#: :mod:`pg_modules.advantages`: TorchRL's classes serve (as in TorchRL's losses).
OUR_ESTIMATORS = {
    ValueEstimators.TD0: advantages.TD0,
    ValueEstimators.TD1: advantages.TD1,
    ValueEstimators.TDLambda: advantages.TDLambda,
    ValueEstimators.GAE: advantages.GAE,
}


def total_loss(losses: TensorDictBase) -> torch.Tensor:
    """Sum of the ``loss_*`` entries of a loss module's output (the metrics left out).

    Example:
        >>> from tensordict import TensorDict
        >>> total_loss(TensorDict(loss_actor=torch.tensor(1.0), loss_value=torch.tensor(0.5), entropy=torch.tensor(9.0)))
        tensor(1.5000)
    """
    # the loss_* entries are tensors, and every loss writes one: the sum is never sum()'s int 0
    return cast(torch.Tensor, sum(cast(torch.Tensor, value) for key, value in losses.items() if key.startswith(LOSS_PREFIX)))


def key_list(keys: NestedKey | list[NestedKey]) -> list[NestedKey]:
    """A key, or a list of keys (a composite action's heads), as a list of unravelled keys.

    Example:
        >>> key_list(("action",)), key_list([("agents", "action"), "mode"])
        (['action'], [('agents', 'action'), 'mode'])
    """
    return [unravel_key(keys)] if isinstance(keys, (str, tuple)) else [unravel_key(key) for key in keys]


def sum_heads(value: torch.Tensor | TensorDictBase, batch_shape: torch.Size | None = None) -> torch.Tensor:
    """A composite action's per-head values (log-probabilities, entropies: a tensordict)
    summed over the heads and their feature dimensions, down to ``batch_shape`` (default:
    the tensordict's batch shape; the advantage's, ``[*B, n_agents]``, keeps a grouped
    head's agent dimension); a tensor as it is.

    Example:
        >>> from tensordict import TensorDict
        >>> heads = TensorDict({"move": torch.ones(3, 2), ("grip", "open"): torch.ones(3)}, [3])
        >>> sum_heads(heads)
        tensor([3., 3., 3.])
        >>> sum_heads(TensorDict({("agents", "move"): torch.ones(3, 2)}, [3]), torch.Size([3, 2])).shape
        torch.Size([3, 2])
    """
    if not isinstance(value, TensorDictBase):
        return value
    if batch_shape is not None and value.batch_size != batch_shape:
        value.batch_size = batch_shape  # a fresh tensordict of the loss's own (a log-prob, a selection)
    return cast(torch.Tensor, value.sum(dim="feature", reduce=True))  # type: ignore[call-overload]  # tensordict's "feature" dim


def estimator_class(value_type: ValueEstimators) -> type[ValueEstimatorBase]:
    """The class a loss builds for ``make_value_estimator(value_type)``: ours (TD0, TD1,
    TDLambda, GAE from :mod:`pg_modules.advantages`), TorchRL's for MAGAE and VTrace.

    Example:
        >>> estimator_class(ValueEstimators.GAE).__module__, estimator_class(ValueEstimators.VTrace).__module__
        ('pg_modules.advantages.temporal_difference', 'torchrl.objectives.value.advantages')
    """
    return OUR_ESTIMATORS.get(value_type) or get_value_estimator_entry(value_type).cls


def _coerce_value_type(value_type):
    if isinstance(value_type, str):
        for member in ValueEstimators:
            if value_type.lower() == member.name.lower():
                return member
        raise KeyError(f"unknown value estimator {value_type!r}: one of {[m.name for m in ValueEstimators]}")
    return value_type


class SampleLogProbDefault:
    """``_AcceptedKeys`` mixin: ``sample_log_prob`` defaults as in TorchRL (``"action_log_prob"``
    unless :func:`~tensordict.nn.composite_lp_aggregate` is on).

    Example:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Keys(SampleLogProbDefault):
        ...     sample_log_prob: str | None = None
        >>> Keys().sample_log_prob
        'action_log_prob'
    """

    def __post_init__(self):
        if getattr(self, "sample_log_prob", "") is None:
            self.sample_log_prob = "sample_log_prob" if composite_lp_aggregate(nowarn=True) else "action_log_prob"


@dataclass
class PolicyGradientKeys(SampleLogProbDefault):
    """The configurable tensordict keys of the Reinforce, A2C and PPO losses: TorchRL's
    names and defaults for those classes (``loss.set_keys(value="v")``...).

    Attributes:
        advantage: read from the input, or written there by the value estimator. ``"advantage"``.
        value_target: the critic's regression target, likewise. ``"value_target"``.
        value: the critic's output ``V(s)``, and the old value ``clip_value`` clips around.
            ``"state_value"``.
        sample_log_prob: the behaviour policy's log-probability (PPO's ratio; V-trace).
            ``"action_log_prob"`` (A2C and PPO take the actor's own key).
        action: the stored action, scored under the current policy, never resampled.
            ``"action"`` (A2C and PPO take the actor's own key).
        reward, done, terminated: under ``"next"``, read by the value estimator.

    Example:
        >>> PolicyGradientKeys().sample_log_prob, PolicyGradientKeys(value="v").value
        ('action_log_prob', 'v')
    """

    advantage: NestedKey = "advantage"
    value_target: NestedKey = "value_target"
    value: NestedKey = "state_value"
    sample_log_prob: NestedKey | None = None
    action: NestedKey = "action"
    reward: NestedKey = "reward"
    done: NestedKey = "done"
    terminated: NestedKey = "terminated"


class PolicyGradientLoss(LossModule):
    """Base of our losses: TorchRL's :class:`~torchrl.objectives.LossModule` plus what the policy-gradient losses share.

    A subclass's ``forward`` writes its equation top to bottom and calls these steps in one line
    each: the advantage (:meth:`_advantage`: the input's, else the value estimator's), the stored
    action's log-probability (:meth:`_log_prob_and_trunk`), the entropy terms (:meth:`_add_entropy`),
    the critic loss (:meth:`_add_critic_loss`) and the reduction (:meth:`_reduce_losses`).
    Subclasses set :attr:`loss_names` (a row of :data:`LOSS_NAMES`) and :meth:`_default_out_keys`.

    Args:
        actor_network: a probabilistic actor.
        critic_network: the critic, or ``None``.

    Keyword Args:
        functional: functionalise the networks (``convert_to_functional``).
        reduction: ``"none"`` (the batch shape), ``"mean"`` or ``"sum"``; ``None`` is ``"mean"``.
        loss_critic_type: ``"l1"``, ``"l2"`` or ``"smooth_l1"``.
        separate_losses: critic parameters shared with the actor (a common trunk) are detached
            copies: they get no gradient from the critic loss.
        delay_actor, delay_critic: keep target parameters of the actor, of the critic.

    The subclasses share these TorchRL arguments too: ``clip_value`` (clip ``V(s)`` to
    ``value +- clip_value`` around the input's ``value`` and keep the larger of the clipped and
    unclipped losses), ``samples_mc_entropy`` (samples of the entropy estimate where there is no
    closed form), ``actor`` and ``critic`` (deprecated aliases of the networks); ``gamma`` and
    ``advantage_key``, ``value_target_key`` (``value_key``) raise as in TorchRL
    (:meth:`_refuse_deprecated_arguments`: use ``make_value_estimator`` and ``set_keys``).

    Example:
        >>> from torch import nn
        >>> from torchrl.data import Categorical
        >>> from pg_modules.modules import categorical_actor, value_critic
        >>> from pg_modules.objectives import A2CLoss
        >>> loss = A2CLoss(categorical_actor(nn.Linear(4, 2), Categorical(2)), value_critic(nn.Linear(4, 1)), reduction=None)
        >>> isinstance(loss, PolicyGradientLoss), loss.reduction
        (True, 'mean')
    """

    #: estimator key -> attribute of this loss's ``tensor_keys`` that feeds it
    ESTIMATOR_KEYS = {
        "advantage": "advantage",
        "value_target": "value_target",
        "value": "value",
        "reward": "reward",
        "done": "done",
        "terminated": "terminated",
        "sample_log_prob": "sample_log_prob",
    }
    #: the ValueEstimators members accepted by ``make_value_estimator`` (TorchRL's list)
    SUPPORTED_VALUE_ESTIMATORS = tuple(ValueEstimators)
    #: whether ``forward`` leaves the estimator's outputs in the caller's tensordict
    #: (TorchRL's ReinforceLoss does; its A2C and PPO losses work on a shallow copy)
    writes_estimates_to_input = False
    #: attribute name of the critic (``qvalue_network`` for QAC)
    critic_name = "critic_network"
    #: how error messages name the loss (TorchRL's wording)
    _message_name = "the loss"
    loss_names: dict

    actor_network: TensorDictModule
    actor_network_params: TensorDictParams | None
    target_actor_network_params: TensorDictParams | None
    critic_network: TensorDictModule | None
    critic_network_params: TensorDictParams | None
    target_critic_network_params: TensorDictParams | None

    samples_mc_entropy = 1
    _in_keys = None
    _out_keys = None

    # ------------------------------------------------------------ construction
    @staticmethod
    def _resolve_networks(actor_network, critic_network, actor=None, critic=None, kwargs=None):
        """TorchRL's deprecated ``actor=`` / ``critic=`` and removed ``*_coef`` arguments."""
        kwargs = dict(kwargs or {})
        for removed in ("entropy_coef", "critic_coef"):
            if removed in kwargs:
                raise TypeError(f"'{removed}' has been removed in torchrl v0.11. Please use '{removed}f' instead.")
        if kwargs:  # TorchRL ignores them silently
            warnings.warn(f"ignored unknown keyword arguments {sorted(kwargs)}", UserWarning, stacklevel=3)
        return (actor if actor is not None else actor_network, critic if critic is not None else critic_network)

    def __init__(
        self,
        actor_network,
        critic_network,
        *,
        functional: bool,
        reduction: str | None,
        loss_critic_type: str,
        separate_losses: bool = False,
        delay_actor: bool = False,
        delay_critic: bool = False,
    ) -> None:
        """Validates the options every loss has and registers the actor and the critic,
        functionalised when ``functional`` (target parameters for the ``delay_*`` ones)."""
        if reduction is None:
            reduction = "mean"
        if reduction not in REDUCTIONS:
            raise ValueError(f"reduction must be one of {REDUCTIONS} (or None for 'mean'), got {reduction!r}")
        if loss_critic_type not in LOSS_CRITIC_TYPES:
            raise ValueError(f"loss_critic_type must be one of {LOSS_CRITIC_TYPES}, got {loss_critic_type!r}")
        self._functional = functional
        super().__init__()
        self.reduction = reduction
        self.loss_critic_type = loss_critic_type
        self.separate_losses = separate_losses
        name = self.critic_name
        if functional:
            self.convert_to_functional(actor_network, "actor_network", create_target_params=delay_actor)
        else:
            self.actor_network = actor_network
            self.actor_network_params = self.target_actor_network_params = None
        if functional and critic_network is not None:
            # with separate_losses, critic parameters shared with the actor are detached copies
            shared = list(actor_network.parameters()) if separate_losses else None
            self.convert_to_functional(critic_network, name, create_target_params=delay_critic, compare_against=shared)
        else:
            setattr(self, name, critic_network)
            setattr(self, f"{name}_params", None)
            setattr(self, f"target_{name}_params", None)

    def _refuse_deprecated_arguments(self, gamma: float | None = None, **keys: NestedKey | None) -> None:
        """Raises, as TorchRL does, for ``gamma`` and the ``*_key`` constructor arguments (``advantage=advantage_key``
        ...) that are set: they belong to ``make_value_estimator`` and ``set_keys``."""
        if gamma is not None:
            raise TypeError(_GAMMA_LMBDA_DEPREC_ERROR)
        self._set_deprecated_ctor_keys(**keys)

    def _keys_from_actor(self) -> None:
        """``action`` and ``sample_log_prob`` from the actor's keys, as TorchRL's A2C and PPO do."""
        try:
            log_prob_keys, action_keys = self.actor_network.log_prob_keys, self.actor_network.dist_sample_keys
        except AttributeError:
            return
        if len(log_prob_keys) > 1:  # a composite action: one key per head
            self.set_keys(sample_log_prob=list(log_prob_keys), action=list(action_keys))
        else:
            self.set_keys(sample_log_prob=log_prob_keys[0], action=action_keys[0])

    @property
    def functional(self) -> bool:
        return self._functional

    @property
    def _critic(self) -> TensorDictModule | None:
        """The critic network (``None`` for a REINFORCE without baseline network)."""
        return getattr(self, self.critic_name)

    def _shared_trunk(self):
        """``(trunk output key, critic head)`` when actor and critic are the policy and value
        halves of one :class:`~torchrl.modules.ActorValueOperator` (the same trunk module
        first) and the critic's head is a plain one-in one-out module; else ``None``."""
        if "_shared_trunk_parts" not in self.__dict__:
            value_key = getattr(self.tensor_keys, "value", None)  # QAC's critic is an action-value one
            self.__dict__["_shared_trunk_parts"] = shared_value_head(self.actor_network, self._critic, value_key)
        return self.__dict__["_shared_trunk_parts"]

    def _params(self, network_name: str, params: TensorDictBase | None = None):
        """Context running ``self.<network_name>`` with ``params`` (default: the loss's own)."""
        if params is None and self.functional:
            params = getattr(self, f"{network_name}_params")
        return with_params(getattr(self, network_name), params)

    # ------------------------------------------------------------------ keys
    def _forward_value_estimator_keys(self, **kwargs) -> None:
        estimator = self._value_estimator
        if estimator is not None:
            accepted = estimator._AcceptedKeys.__dataclass_fields__
            estimator.set_keys(
                **{
                    key: getattr(self.tensor_keys, attr)
                    for key, attr in self.ESTIMATOR_KEYS.items()
                    if key in accepted and hasattr(self.tensor_keys, attr)
                }
            )
        self._in_keys = None

    def _extra_in_keys(self) -> list:
        """Inputs beyond the action, the actor's and the estimator's rewards and flags: the
        critic's, at ``s`` and at ``s'`` (the estimator bootstraps there)."""
        critic = self._critic
        return [] if critic is None else [*critic.in_keys, *[("next", key) for key in critic.in_keys]]

    def _set_in_keys(self) -> None:
        keys = self.tensor_keys
        actor_keys = self.actor_network.in_keys
        in_keys = [
            *key_list(keys.action),
            *[("next", key) for key in (keys.reward, keys.done, keys.terminated)],
            *actor_keys,
            *[("next", key) for key in actor_keys],
            *self._extra_in_keys(),
        ]
        self._in_keys = list(dict.fromkeys(unravel_key(key) for key in in_keys))

    @property
    def in_keys(self):
        if self._in_keys is None:
            self._set_in_keys()
        return self._in_keys

    @in_keys.setter
    def in_keys(self, values):
        self._in_keys = values

    @property
    def out_keys(self):
        return self._default_out_keys() if self._out_keys is None else self._out_keys

    @out_keys.setter
    def out_keys(self, values):
        self._out_keys = None if values is None else list(values)

    def reset_out_keys(self):
        self._out_keys = None
        return super().reset_out_keys()

    def _default_out_keys(self) -> list:  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def _entropy_out_keys(self) -> list:
        return ["entropy", self.loss_names["entropy"]]

    # ------------------------------------------------------------ estimators
    def _default_value_type(self):
        return self.default_value_estimator

    def _default_value_estimator(self):
        self.make_value_estimator(None)

    def _estimator_kwargs(self, value_type: type, hyperparams: dict) -> dict:
        """Defaults for an estimator built from its class: the critic as ``value_network``
        (and, for :class:`~pg_modules.advantages.MonteCarloReturn`, as its baseline)."""
        accepts = inspect.signature(value_type).parameters
        passes_on = any(param.kind is inspect.Parameter.VAR_KEYWORD for param in accepts.values())
        if self._critic is not None and ("value_network" in accepts or passes_on):
            hyperparams.setdefault("value_network", self._critic)
            if issubclass(value_type, MonteCarloReturn):
                hyperparams.setdefault("baseline", "value")
        return hyperparams

    def make_value_estimator(self, value_type=None, **hyperparams):
        """Builds the estimator that fills in ``advantage`` and ``value_target``.

        ``value_type`` is ``None`` (the loss's default), a
        :class:`~torchrl.objectives.value.ValueEstimatorBase` instance (used as it is), a
        subclass (built with ``hyperparams``; the critic is its ``value_network`` unless
        given), or a :class:`~torchrl.objectives.utils.ValueEstimators` member (or its
        name): our class of that name (TorchRL's for MAGAE and VTrace), with TorchRL's
        default hyperparameters (:func:`~torchrl.objectives.utils.default_value_kwargs`)
        updated by ``hyperparams``. Members the loss does not support raise
        ``NotImplementedError``. Returns the loss.
        """
        if value_type is None:
            value_type = self._default_value_type()
        device = self._default_device
        if device is not None:
            hyperparams.setdefault("device", device)
        if isinstance(value_type, ValueEstimatorBase):
            estimator = value_type
            self.value_type = type(value_type)
        elif isinstance(value_type, type) and issubclass(value_type, ValueEstimatorBase):
            estimator = value_type(**self._estimator_kwargs(value_type, hyperparams))
            self.value_type = value_type
        else:
            value_type = _coerce_value_type(value_type)
            if value_type not in self.SUPPORTED_VALUE_ESTIMATORS:
                raise NotImplementedError(
                    f"Value type {value_type!r} is not implemented for loss {type(self).__name__}. "
                    f"Supported value types: {sorted(member.name for member in self.SUPPORTED_VALUE_ESTIMATORS)}."
                )
            self._check_enum_estimator(value_type)
            estimator = estimator_class(value_type).for_loss(self, **{**default_value_kwargs(value_type), **hyperparams})
            self.value_type = value_type
        self._value_estimator = estimator
        self._forward_value_estimator_keys()
        return self

    def _check_enum_estimator(self, value_type) -> None:
        """Hook: refuse a ValueEstimators member the loss cannot use as it is built."""

    def _estimate(self, tensordict: TensorDictBase) -> None:
        """Runs the value estimator on ``tensordict`` with the critic's (detached) parameters."""
        params, target_params = self._estimator_params()
        self.value_estimator(tensordict, params=params, target_params=target_params)

    def _estimator_params(self) -> tuple[TensorDictBase | None, TensorDictBase | None]:
        """``(params, target_params)`` of the critic for the value estimator: TorchRL's detached parameters
        and target parameters; for our estimators running under ``no_grad`` the parameters themselves,
        and without a target network the same set twice (which the estimator then swaps in once)."""
        params = getattr(self, f"{self.critic_name}_params") if self.functional else None
        estimator = self.value_estimator
        runs_without_grad = isinstance(estimator, MonteCarloReturn) or (
            isinstance(estimator, _Estimator) and not estimator.differentiable
        )
        if params is not None and not runs_without_grad:
            params = params.detach()
        target_name = f"target_{self.critic_name}_params"
        if runs_without_grad and params is not None and target_name not in self._modules and target_name not in self.__dict__:
            return params, params
        return params, getattr(self, target_name)

    def _advantage(self, tensordict: TensorDictBase, *, values_given: bool = False) -> torch.Tensor:
        """The input's ``advantage`` (never recomputed), else the estimator's, written into
        ``tensordict``; rescaled by ``advantage_norm`` when set. With ``values_given`` the
        estimator keeps the ``V(s)`` and ``V(s')`` already in ``tensordict``
        (:meth:`_values_for_estimator`)."""
        advantage = tensordict.get(self.tensor_keys.advantage, None)
        computed = advantage is None
        if computed:
            with set_skip_existing(True) if values_given else nullcontext():
                self._estimate(tensordict)
            advantage = tensordict.get(self.tensor_keys.advantage)
        if getattr(self, "advantage_norm", None) is not None:
            advantage = self._scale_advantage(advantage, tensordict, update=computed)
        return advantage

    def _values_for_estimator(self, tensordict: TensorDictBase) -> torch.Tensor | None:
        """``V(s)`` with the critic's gradient, for a loss about to run its own estimator and then
        its critic loss: one pass of the critic over the states and next states stacked, where
        the estimator would run it without gradient and the critic loss again on the states.

        ``V(s)`` and ``V(s')`` go into ``tensordict`` detached, which the estimator then keeps
        (``_advantage(..., values_given=True)``); the returned ``V(s)`` is the critic loss's.
        The same values and gradients as the two passes (docs/design.md, "One critic pass").

        Args:
            tensordict: the batch (the loss's own copy).

        Returns:
            ``V(s)``, or ``None`` (nothing written) where the loss runs no estimator (the input
            has an ``advantage``) or the estimator's own pass differs: not
            one of our TD-family estimators on the loss's critic with its parameters (no target
            network, not shifted, no chunks, ``skip_existing`` not false), a
            critic that is not a plain one-in one-out module, a shared trunk, ``clip_value``,
            observations of :data:`~pg_modules.advantages.temporal_difference.REUSE_NEXT_STATE_FEATURES`
            features or more (the estimator then skips next states that are the next step's), or
            under ``torch.compile``.
        """
        estimator, critic, key = self.value_estimator, self._critic, self.tensor_keys.value
        if (
            is_dynamo_compiling()
            or critic is None
            or self.critic_coeff is None
            or (self.clip_value is not None and bool(self.clip_value))
            or not isinstance(estimator, _Estimator)
            or estimator.value_network is not critic
            or estimator.shifted
            or estimator.value_chunk_size is not None
            or estimator.num_chunks is not None
            or estimator.skip_existing is False
            or estimator.tensor_keys.value != key
            or self._shared_trunk() is not None
            or tensordict.batch_dims < 1
            or self.tensor_keys.advantage in tensordict.keys(True)
        ):
            return None
        module = tensor_module(critic, key) if _same_parameters(*self._estimator_params()) else None
        if module is None:
            return None
        in_key = critic.in_keys[0]
        state, next_state = tensordict.get(in_key, None), tensordict.get(("next", in_key), None)
        if state is None or next_state is None or state.shape != next_state.shape:
            return None
        if state[(0,) * tensordict.batch_dims].numel() >= REUSE_NEXT_STATE_FEATURES:
            return None
        with self._params(self.critic_name):
            both = module(torch.stack([state, next_state], 0))
        value = both[0]
        tensordict.set(key, value.detach())
        tensordict.set(("next", key), both[1].detach())
        return value

    def _scale_advantage(self, advantage, tensordict, *, update: bool) -> torch.Tensor:
        """``advantage / advantage_norm.scale()``; the statistics learn the fresh value targets
        (valid rows only) in training mode, when the loss ran its own estimator (TorchRL's rule)."""
        if update and self.training:
            value_target = tensordict.get(self.tensor_keys.value_target, None)
            if value_target is None:
                raise KeyError(
                    f"advantage_norm requires the value target ({self.tensor_keys.value_target!r}) in the input "
                    "tensordict to update the return statistics; the value estimator is expected to write it."
                )
            valid = None
            for key in self._loss_mask_keys():
                mask = tensordict.get(key, None)
                if mask is not None:
                    mask = mask.bool()
                    while mask.ndim >= value_target.ndim and mask.shape[-1] == 1:
                        mask = mask.squeeze(-1)
                    valid = mask if valid is None else valid & mask
            self.advantage_norm.update(value_target if valid is None else value_target[valid])
        return advantage / self.advantage_norm.scale()

    # --------------------------------------------------------------- policy
    def _policy(self, tensordict: TensorDictBase, *, isolate: bool = False, params=None, need_dist: bool = True):
        """``(log pi(a|s), pi(.|s))`` for the stored action: :meth:`_log_prob_and_trunk` without the trunk output.

        Example:
            >>> from torch import nn
            >>> from tensordict import TensorDict
            >>> from torchrl.data import Categorical
            >>> from pg_modules.modules import categorical_actor
            >>> from pg_modules.objectives import ReinforceLoss
            >>> loss = ReinforceLoss(categorical_actor(nn.Linear(4, 2), Categorical(2)))
            >>> log_prob, dist = loss._policy(TensorDict(observation=torch.randn(3, 4), action=torch.ones(3, dtype=torch.long)))
            >>> log_prob.shape
            torch.Size([3])
        """
        log_prob, dist, _ = self._log_prob_and_trunk(tensordict, isolate=isolate, params=params, need_dist=need_dist)
        return log_prob, dist

    def _log_prob_and_trunk(self, tensordict: TensorDictBase, *, isolate: bool = False, params=None, need_dist: bool = True):
        """``log pi(a|s)`` of the stored action under the current parameters (or ``params``).

        Args:
            tensordict: the batch; the actor writes its intermediate outputs into it unless ``isolate``.
            isolate: run the actor on a selection of its inputs (TorchRL's A2C runs it on a copy).
            params: actor parameters to use instead of the loss's own.
            need_dist: without it a categorical_actor's distribution may come back as ``None``.

        Returns:
            ``(log_prob, dist, trunk_output)``: a :class:`~tensordict.nn.CompositeDistribution`'s
            log-probability is a tensordict of one ``<head>_log_prob`` per head (see :func:`sum_heads`);
            ``trunk_output`` is the shared trunk's output (:meth:`_shared_trunk`) for the critic's head,
            else ``None``.
        """
        actor = self.actor_network
        observation = tensordict.get(actor.in_keys[0], None) if is_lean_categorical(actor) else None
        if observation is not None:  # a categorical_actor: its network and the log-pmf, no Categorical
            log_prob, dist = self._categorical_log_prob(tensordict, observation, params, isolate=isolate, need_dist=need_dist)
            return log_prob, dist, None
        source = tensordict.select(*actor.in_keys, strict=False) if isolate else tensordict
        with self._params("actor_network", params):
            dist = actor.get_dist(source)
        trunk = self._shared_trunk()
        trunk_output = source.get(trunk[0], None) if trunk is not None and params is None else None
        if isinstance(dist, CompositeDistribution):
            # every head's stored sample, scored head by head (TorchRL's composite_lp_aggregate(False))
            action = tensordict.select(*dist.dists.keys())
            self._check_no_grad(action)
            with set_composite_lp_aggregate(False):
                return dist.log_prob(action), dist, trunk_output
        return dist.log_prob(self._stored_action(tensordict)), dist, trunk_output

    def _categorical_log_prob(self, tensordict: TensorDictBase, observation: torch.Tensor, params, *, isolate, need_dist):
        """``(log pi(a|s), Categorical or None)`` of a categorical_actor (:func:`~pg_modules.modules.collection.is_lean_categorical`):
        its network on the observation, then the operations of ``torch.distributions.Categorical``'s
        ``__init__`` and ``log_prob`` without the argument checks or the tensordict round trip; the
        distribution only when ``need_dist``, else the normalised logits by one fused ``log_softmax``."""
        action = self._stored_action(tensordict)
        modules = cast(TensorDictSequential, self.actor_network).module
        params_module = cast(TensorDictModule, modules[0])
        with self._params("actor_network", params):
            logits = params_module.module(observation)
        if not isolate:
            tensordict.set(params_module.out_keys[0], logits)
        if not is_dynamo_compiling() and action.is_floating_point() and (action != action.round()).any():
            raise ValueError(f"{self.tensor_keys.action} holds non-integer actions for a categorical actor")
        if need_dist:
            dist = cast(ProbabilisticTensorDictModule, modules[1]).distribution_class(logits=logits)
            normalized = dist.logits
        else:
            dist, normalized = None, torch.nn.functional.log_softmax(logits, dim=-1)
        index, log_pmf = torch.broadcast_tensors(action.long().unsqueeze(-1), normalized)
        return log_pmf.gather(-1, index[..., :1]).squeeze(-1), dist

    def _stored_action(self, tensordict: TensorDictBase) -> torch.Tensor:
        action = tensordict.get(self.tensor_keys.action)
        self._check_no_grad(action)
        return action

    def _check_no_grad(self, action: torch.Tensor | TensorDictBase) -> None:
        if action.requires_grad:
            raise RuntimeError(f"tensordict stored {self.tensor_keys.action} requires grad.")

    def _entropy(self, dist, batch_shape: torch.Size | None = None) -> torch.Tensor | TensorDictBase:
        """``H(pi(.|s))`` with a trailing singleton: the closed form where there is a finite
        one, else TorchRL's Monte-Carlo estimate ``-mean log pi(a~)`` over
        ``samples_mc_entropy`` fresh samples (reparameterised when possible, so that the
        estimate carries the entropy's gradient). A composite distribution gives a
        tensordict of one entropy per head (each head's closed form or estimate, as
        :func:`torchrl.modules.distributions.utils.composite_entropy`), over ``batch_shape``
        (the advantage's) when given."""
        if isinstance(dist, CompositeDistribution):
            with set_composite_lp_aggregate(False):
                if all(has_analytic_entropy(head) or head.has_rsample for head in dist.dists.values()):
                    entropy = composite_entropy(dist, self.samples_mc_entropy)
                else:  # a head with neither: the joint estimate from scored samples
                    _, log_prob = sample_and_log_prob(dist, (self.samples_mc_entropy,), reparameterize=False)
                    entropy = -log_prob.select(*key_list(self.tensor_keys.sample_log_prob)).mean(0)
            if batch_shape is not None and entropy.batch_size != batch_shape:
                entropy.batch_size = batch_shape
            return entropy.unsqueeze(-1)
        if has_analytic_entropy(dist):
            entropy = dist.entropy()
            if is_dynamo_compiling():
                # no data-dependent branch in a compiled graph: the estimate where the closed form is not finite
                _, log_prob = sample_and_log_prob(dist, (self.samples_mc_entropy,), reparameterize=dist.has_rsample)
                return torch.where(entropy.isfinite(), entropy, -log_prob.mean(0)).unsqueeze(-1)
            if entropy.isfinite().all():
                return entropy.unsqueeze(-1)
        _, log_prob = sample_and_log_prob(dist, (self.samples_mc_entropy,), reparameterize=dist.has_rsample)
        return -log_prob.mean(0).unsqueeze(-1)

    #: whether the output reports each head's entropy under ``composite_entropy`` (TorchRL's PPO does)
    reports_head_entropy = False

    def _add_entropy(self, out: TensorDictBase, dist, batch_shape: torch.Size | None = None) -> None:
        entropy = self._entropy(dist, batch_shape)
        if is_tensor_collection(entropy) and self.reports_head_entropy:
            out.set("composite_entropy", entropy.detach())
        out.set("entropy", sum_heads(entropy).detach().mean())
        out.set(self.loss_names["entropy"], self._entropy_loss(entropy))

    def _entropy_loss(self, entropy: torch.Tensor | TensorDictBase) -> torch.Tensor:
        """``-c * H``: one coefficient for the sum of the heads' entropies, or, given
        ``entropy_coeff`` as a mapping, each head's own (keyed by the entropy's nested
        key, e.g. ``("action", "move_entropy")``; a head without one raises)."""
        coefficients = getattr(self, "_entropy_coeff_map", None)
        if coefficients is None:
            return -self.entropy_coeff * sum_heads(entropy)
        if not isinstance(entropy, TensorDictBase):
            raise ValueError(
                f"entropy_coeff is a mapping {coefficients}, but the actor's distribution has a single head: pass one number"
            )
        loss = None
        for head, head_entropy in entropy.items(include_nested=True, leaves_only=True):
            if head not in coefficients:
                raise KeyError(f"Missing entropy coeff for head '{head}'")
            # the head's own feature dims summed (a Normal head's event dims), as for one coefficient
            head_entropy = (
                head_entropy.flatten(entropy.batch_dims).sum(-1) if head_entropy.ndim > entropy.batch_dims else head_entropy
            )
            term = -coefficients[head] * head_entropy
            loss = term if loss is None else loss + term
        return cast(torch.Tensor, loss)

    # --------------------------------------------------------------- critic
    def _critic_value(
        self, tensordict: TensorDictBase, *, isolated: bool, trunk_output: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``V(s)`` under the loss's critic parameters.

        Args:
            tensordict: the batch.
            isolated: the critic reads a selection of ``tensordict`` and writes nothing into it (a
                plain one-in one-out critic then runs on the tensor, :func:`pg_modules.utils.tensor_module`);
                else it runs on ``tensordict``.
            trunk_output: the shared trunk's output that the actor just computed
                (:meth:`_log_prob_and_trunk`): only the critic's head runs on it.

        Returns:
            ``V(s)``.
        """
        if trunk_output is not None:
            return self._critic_head_value(trunk_output)
        critic, key = cast(TensorDictModule, self._critic), self.tensor_keys.value  # only losses with a critic call this
        with self._params(self.critic_name):
            if isolated:
                module = tensor_module(critic, key)
                if module is not None:
                    observation = tensordict.get(critic.in_keys[0], None)
                    if observation is not None:
                        return module(observation)
                tensordict = tensordict.select(*critic.in_keys, strict=False)
            return critic(tensordict).get(key)

    def _critic_head_value(self, trunk_output: torch.Tensor) -> torch.Tensor:
        """``V(s)`` from the critic's head alone on the shared trunk's output (detached for functional
        ``separate_losses``, as the critic's detached copy of the trunk would give)."""
        # _shared_trunk only matches a head that tensor_module takes
        head = cast(torch.nn.Module, tensor_module(self._shared_trunk()[1], self.tensor_keys.value))
        with self._params(self.critic_name):
            return head(trunk_output.detach() if self.separate_losses and self.functional else trunk_output)

    def _old_value(self, tensordict: TensorDictBase) -> torch.Tensor | None:
        """The input's ``value`` (the collector's ``V(s)``) that ``clip_value`` clips around, read
        before the critic runs (a critic run on ``tensordict`` overwrites it); ``None`` without
        ``clip_value``, and a ``KeyError`` (TorchRL's) when it is set and the entry is missing."""
        # a 0 coefficient is no clipping, as in TorchRL; a compiled graph cannot test a buffer's value (it then clips at 0)
        if self.clip_value is None or (not is_dynamo_compiling() and not self.clip_value):
            return None
        old_value = tensordict.get(self.tensor_keys.value, None)
        if old_value is None:
            raise KeyError(
                f"clip_value is set to {self.clip_value}, but the key {self.tensor_keys.value} was not found in the input "
                f"tensordict. Make sure that the value_key passed to {self._message_name} exists in the input "
                "tensordict."
            )
        return old_value

    def _value_loss(self, tensordict: TensorDictBase, value: torch.Tensor, old_value: torch.Tensor | None):
        """``critic_coeff * d(V(s), value_target)`` (unreduced) for the critic's ``value``, clipped
        to ``old_value +- clip_value`` (:meth:`_old_value`) as TorchRL does; returns it with the
        clip fraction (``None`` without clipping) and the target."""
        keys = self.tensor_keys
        target = tensordict.get(keys.value_target, None)
        if target is None:
            raise KeyError(
                f"the key {keys.value_target} was not found in the input tensordict. Make sure you provided the "
                "right key and the value_target (i.e. the target return) has been retrieved accordingly: value "
                "estimators such as GAE, TD0/TD1/TDLambda and MonteCarloReturn write a 'value_target' entry."
            )
        loss = distance_loss(target, value, loss_function=self.loss_critic_type)
        clip_fraction = None
        if old_value is not None:  # exactly when clip_value is set (a missing entry raised in _old_value)
            delta = value - old_value
            clipped = delta.clamp(-self.clip_value, self.clip_value)
            with torch.no_grad():
                clip_fraction = (delta != clipped).to(value.dtype).mean()
            clipped_loss = distance_loss(target, old_value + clipped, loss_function=self.loss_critic_type)
            loss = torch.maximum(loss, clipped_loss)  # the more pessimistic of the two
        if self.critic_coeff is not None:
            loss = self.critic_coeff * loss
        return loss, clip_fraction, target

    def loss_critic(self, tensordict: TensorDictBase, trunk_output: torch.Tensor | None = None):
        """The critic loss (TorchRL's Reinforce and A2C method): the critic reads its inputs from ``tensordict``.

        Args:
            tensordict: the batch, with ``value_target``.
            trunk_output: the shared trunk's output, if the actor just computed it (see :meth:`_critic_value`).

        Returns:
            ``(critic loss, clip fraction)``, unreduced; the clip fraction is ``None`` without ``clip_value``.
        """
        old_value = self._old_value(tensordict)
        value = self._critic_value(tensordict, isolated=True, trunk_output=trunk_output)
        loss, clip_fraction, _ = self._value_loss(tensordict, value, old_value)
        return loss, clip_fraction

    def _add_critic_loss(
        self,
        out: TensorDictBase,
        tensordict: TensorDictBase,
        trunk_output: torch.Tensor | None = None,
        value: torch.Tensor | None = None,
    ) -> None:
        """Writes the critic loss, and ``value_clip_fraction`` / ``explained_variance`` where there are any, into ``out``;
        on ``value``, the ``V(s)`` of :meth:`_values_for_estimator`, when given (never with ``clip_value``)."""
        if value is None:
            loss, clip_fraction, *extra = self.loss_critic(tensordict, trunk_output)
        else:
            loss, clip_fraction, _ = self._value_loss(tensordict, value, None)
            extra = []
        out.set(self.loss_names["critic"], loss)
        if clip_fraction is not None:
            out.set("value_clip_fraction", clip_fraction)
        if extra and extra[0] is not None:
            out.set("explained_variance", extra[0])

    # ------------------------------------------------------------ reduction
    def _reduce_losses(self, out: TensorDictBase, tensordict: TensorDictBase) -> TensorDictBase:
        """Reduce each ``loss_*`` entry with ``self.reduction`` (honouring TorchRL's loss masks);
        the trailing singleton goes, so ``"none"`` gives the batch shape."""
        if not out.is_locked and all(
            isinstance(name, str) and not isinstance(value, TensorDictBase) for name, value in out.items()
        ):
            return self._reduce_flat_losses_in_place(out, tensordict)
        # never None: fn returns a value for every leaf
        return cast(
            TensorDictBase,
            out.named_apply(
                lambda name, value: self._reduce_loss(value, tensordict).squeeze(-1) if name.startswith(LOSS_PREFIX) else value
            ),
        )

    def _reduce_flat_losses_in_place(self, out: TensorDictBase, tensordict: TensorDictBase) -> TensorDictBase:
        """:meth:`_reduce_losses` of a flat, unlocked output, entry by entry into ``out`` itself
        (what ``named_apply`` computes into a new tensordict)."""
        for name in [name for name in out.keys() if name.startswith(LOSS_PREFIX)]:
            out.set(name, self._reduce_loss(out.get(name), tensordict).squeeze(-1))
        return out


def check_entropy_coeff(entropy_coeff) -> tuple[float, dict | None]:
    """``(scalar coefficient, per-head mapping or None)``: ``0.01`` for ``None`` (TorchRL's
    default); a mapping (one coefficient per head of a composite action, keyed by the
    head's entropy key) gives ``(0.0, {key: float})``, as TorchRL's PPO stores it.

    Example:
        >>> check_entropy_coeff(None), check_entropy_coeff({("action", "move_entropy"): 0.1})
        ((0.01, None), (0.0, {('action', 'move_entropy'): 0.1}))
    """
    if entropy_coeff is None:
        return 0.01, None
    if isinstance(entropy_coeff, Mapping):
        return 0.0, {unravel_key(key): float(value) for key, value in entropy_coeff.items()}
    if not isinstance(entropy_coeff, (float, int, torch.Tensor)):
        raise TypeError(f"entropy_coeff must be a float or a Mapping[str, float], got {type(entropy_coeff).__name__}")
    return float(entropy_coeff), None

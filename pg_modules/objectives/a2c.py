"""A2C (Mnih et al. 2016): advantage actor-critic, a drop-in for TorchRL's A2CLoss."""

from __future__ import annotations

from collections.abc import Mapping

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torchrl.modules.value_norm import ValueNorm
from torchrl.objectives.utils import ValueEstimators

from pg_modules.objectives.base import LOSS_NAMES, PolicyGradientKeys, PolicyGradientLoss, check_entropy_coeff, sum_heads

__all__ = ["A2CLoss"]


class A2CLoss(PolicyGradientLoss):
    """A2C loss ``-log pi(a|s) * A`` with a learned ``V(s)``: :class:`torchrl.objectives.A2CLoss`'s
    arguments, defaults, keys and outputs (``loss_objective``, ``loss_critic``, ``entropy``,
    ``loss_entropy``).

    The advantage is the input's ``advantage`` when there is one (computed once per batch,
    e.g. by an estimator in the training loop), else the value estimator's: TorchRL's
    default, GAE with ``gamma=0.99, lmbda=0.95`` (ours when :mod:`pg_modules.advantages`
    has it), or any other set with :meth:`make_value_estimator` (TD0, TD1, TDLambda, GAE,
    MAGAE, VTrace, or estimator classes/instances such as our
    :class:`~pg_modules.advantages.MonteCarloReturn`). The input tensordict is not
    modified. The critic regresses ``V(s)`` on ``value_target`` (``critic_coeff`` times
    ``loss_critic_type``, clipped with ``clip_value``).

    With :class:`~pg_modules.advantages.TD0` and one update per env step this is the online
    actor-critic (``algo=online_ac``); see docs/design.md for where the estimators sit between it
    and REINFORCE.

    Args:
        actor_network: a probabilistic actor.
        critic_network: a ``V(s)`` operator writing ``"state_value"``.

    Keyword Args:
        entropy_bonus: add ``loss_entropy = -entropy_coeff * H``. Default ``True``.
        entropy_coeff: default ``0.01`` (``None``); ``0`` turns the bonus off; a mapping
            gives each head of a composite action its own (keys: the heads' entropy keys).
        critic_coeff: weight of ``loss_critic`` (``1.0``); ``None`` drops the critic loss.
        advantage_norm: a :class:`~torchrl.modules.ValueNorm` dividing the advantage by
            its ``scale()`` (updated with the estimator's value targets in training mode).
        others: as in TorchRL, see :class:`~pg_modules.objectives.base.PolicyGradientLoss`.

    Example:
        >>> import torch
        >>> from torch import nn
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Categorical
        >>> from pg_modules.modules import categorical_actor, value_critic
        >>> loss = A2CLoss(categorical_actor(nn.Linear(4, 2), Categorical(2)), value_critic(nn.Linear(4, 1)))
        >>> data = TensorDict({
        ...     "observation": torch.randn(3, 5, 4), "action": torch.randint(2, (3, 5)),
        ...     "next": {"observation": torch.randn(3, 5, 4), "reward": torch.ones(3, 5, 1),
        ...              "done": torch.zeros(3, 5, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(3, 5, 1, dtype=torch.bool)},
        ... }, [3, 5])
        >>> loss_objective, loss_critic, entropy, loss_entropy = loss(**{
        ...     "_".join(key) if isinstance(key, tuple) else key: data.get(key) for key in loss.in_keys})
        >>> sorted(loss(data).keys())
        ['entropy', 'loss_critic', 'loss_entropy', 'loss_objective']
    """

    _AcceptedKeys = PolicyGradientKeys
    default_keys = _AcceptedKeys
    tensor_keys: PolicyGradientKeys
    default_value_estimator = ValueEstimators.GAE
    loss_names = LOSS_NAMES["A2CLoss"]
    _schedulable_buffers = frozenset({"entropy_coeff", "critic_coeff", "clip_value"})
    _message_name = "A2C"

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential | None = None,
        critic_network: TensorDictModule | None = None,
        *,
        entropy_bonus: bool = True,
        samples_mc_entropy: int = 1,
        entropy_coeff: float | Mapping[NestedKey, float] | None = None,
        critic_coeff: float = 1.0,
        loss_critic_type: str = "smooth_l1",
        advantage_norm: ValueNorm | None = None,
        gamma: float | None = None,
        separate_losses: bool = False,
        advantage_key: str | None = None,
        value_target_key: str | None = None,
        functional: bool = True,
        actor: ProbabilisticTensorDictSequential | None = None,
        critic: TensorDictModule | None = None,
        reduction: str | None = None,
        clip_value: float | None = None,
        **kwargs,
    ):
        actor_network, critic_network = self._resolve_networks(actor_network, critic_network, actor, critic, kwargs)
        entropy_coeff, entropy_coeff_map = check_entropy_coeff(entropy_coeff)
        if actor_network is None or critic_network is None:
            raise TypeError("Missing positional arguments actor_network or critic_network.")
        super().__init__(
            actor_network,
            critic_network,
            functional=functional,
            reduction=reduction,
            loss_critic_type=loss_critic_type,
            separate_losses=separate_losses,
        )
        self._refuse_deprecated_arguments(gamma, advantage=advantage_key, value_target=value_target_key)
        self._entropy_coeff_map = entropy_coeff_map
        self.samples_mc_entropy = samples_mc_entropy
        # TorchRL keeps the truthy value
        self.entropy_bonus = entropy_bonus and (entropy_coeff or bool(entropy_coeff_map))
        device = self._default_device
        self.register_coeff_buffer("entropy_coeff", entropy_coeff, device=device)
        self.register_coeff_buffer("critic_coeff", critic_coeff, device=device)
        self.register_coeff_buffer("clip_value", clip_value, device=device)
        self.advantage_norm = advantage_norm
        self._keys_from_actor()

    def _extra_in_keys(self) -> list:
        return [] if self.critic_coeff is None else super()._extra_in_keys()

    def _default_out_keys(self) -> list:
        keys = [self.loss_names["actor"]]
        if self.critic_coeff is not None:
            keys.append(self.loss_names["critic"])
        return keys + (self._entropy_out_keys() if self.entropy_bonus else [])

    def get_entropy_bonus(self, dist) -> torch.Tensor:
        """``H(pi(.|s))`` with a trailing singleton (TorchRL's method; the heads' sum for a composite action)."""
        return sum_heads(self._entropy(dist))

    def _log_probs(self, tensordict: TensorDictBase):
        """``(log pi(a|s)`` with a trailing singleton``, pi(.|s))`` (TorchRL's method)."""
        log_prob, dist = self._policy(tensordict, isolate=True)
        return sum_heads(log_prob).unsqueeze(-1), dist

    @dispatch()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = tensordict.copy()
        # computing its own advantage: V(s) for the critic loss and the estimator in one critic pass, where it can
        value = self._values_for_estimator(tensordict)
        advantage = self._advantage(tensordict, values_given=value is not None)
        batch_shape = advantage.shape[:-1]
        log_prob, dist, trunk_output = self._log_prob_and_trunk(tensordict, isolate=True, need_dist=bool(self.entropy_bonus))
        # a composite action: the heads' joint log-probability (per agent for grouped heads)
        log_prob = sum_heads(log_prob, batch_shape).unsqueeze(-1)
        out = TensorDict({"loss_objective": -(log_prob * advantage)}, batch_size=[])
        if self.entropy_bonus:
            self._add_entropy(out, dist, batch_shape)
        if self.critic_coeff is not None:
            self._add_critic_loss(out, tensordict, trunk_output, value)
        return self._reduce_losses(out, tensordict)

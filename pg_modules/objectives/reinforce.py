"""REINFORCE (Williams 1992): the Monte-Carlo policy gradient, a drop-in for TorchRL's ReinforceLoss."""

from __future__ import annotations

from collections.abc import Mapping

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torchrl.objectives.utils import ValueEstimators

from pg_modules.advantages import MonteCarloReturn
from pg_modules.objectives.base import LOSS_NAMES, PolicyGradientKeys, PolicyGradientLoss, check_entropy_coeff, sum_heads

__all__ = ["ReinforceLoss"]


class ReinforceLoss(PolicyGradientLoss):
    """REINFORCE loss ``-log pi(a_t|s_t) * A_t``: :class:`torchrl.objectives.ReinforceLoss`'s
    arguments, defaults, keys and outputs (``loss_actor``, ``loss_value``), critic optional.

    With a critic ``V(s)`` (TorchRL's setting) the advantage comes from TorchRL's default
    estimator, GAE (ours when :mod:`pg_modules.advantages` has it), and ``loss_value``
    regresses the critic on ``value_target``. Without one (our addition) this is the
    classical algorithm: the default estimator is
    :class:`~pg_modules.advantages.MonteCarloReturn` (return or reward-to-go,
    discounting, constant baselines) and the output is ``loss_actor`` alone. An
    ``advantage`` already in the input is used as it is (never recomputed); otherwise the
    estimator writes ``advantage`` and ``value_target`` into the input tensordict, as
    TorchRL's loss does, so further calls on the same batch reuse them. The advantage is a
    constant for the actor; the stored ``action`` is scored under the current parameters.

    Args:
        actor_network: a probabilistic actor (e.g. from :mod:`pg_modules.modules`).
        critic_network: optional ``V(s)`` operator writing ``"state_value"``.

    Keyword Args:
        delay_value: keep target critic parameters (``target_critic_network_params``) for
            the estimator's bootstrap. Needs ``functional``.
        entropy_coeff: ours: weight of an entropy bonus (``loss_entropy``); ``0`` (default)
            writes none, as TorchRL; a mapping weighs each head of a composite action
            (keys: the heads' entropy keys). Whether the term exists is fixed here: a
            scheduler may change a nonzero coefficient, not turn it on from ``0``.
        critic_coeff: ours: weight of ``loss_value`` (``1.0``, TorchRL's implicit weight).
        others: TorchRL's, described in :class:`~pg_modules.objectives.base.PolicyGradientLoss`
            (``loss_critic_type``, ``separate_losses``, ``functional``, ``reduction``,
            ``clip_value``, ``samples_mc_entropy``, deprecated ones).

    Example:
        >>> import torch
        >>> from torch import nn
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Categorical
        >>> from pg_modules.modules import categorical_actor
        >>> loss = ReinforceLoss(categorical_actor(nn.Linear(4, 2), Categorical(2)))
        >>> _ = loss.make_value_estimator(gamma=0.9, baseline="batch_mean")
        >>> data = TensorDict({
        ...     "observation": torch.randn(3, 5, 4),
        ...     "action": torch.randint(2, (3, 5)),
        ...     "next": {"reward": torch.ones(3, 5, 1),
        ...              "done": torch.zeros(3, 5, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(3, 5, 1, dtype=torch.bool)},
        ... }, [3, 5])
        >>> losses = loss(data)
        >>> sorted(losses.keys())
        ['loss_actor']
        >>> losses["loss_actor"].backward()
    """

    _AcceptedKeys = PolicyGradientKeys
    default_keys = _AcceptedKeys
    tensor_keys: PolicyGradientKeys
    default_value_estimator = ValueEstimators.GAE
    loss_names = LOSS_NAMES["ReinforceLoss"]
    writes_estimates_to_input = True
    _schedulable_buffers = frozenset({"clip_value", "entropy_coeff", "critic_coeff"})
    _message_name = "Reinforce"

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        critic_network: TensorDictModule | None = None,
        *,
        delay_value: bool = False,
        loss_critic_type: str = "smooth_l1",
        gamma: float | None = None,
        advantage_key: str | None = None,
        value_target_key: str | None = None,
        separate_losses: bool = False,
        functional: bool = True,
        actor: ProbabilisticTensorDictSequential | None = None,
        critic: TensorDictModule | None = None,
        reduction: str | None = None,
        clip_value: float | None = None,
        entropy_coeff: float | Mapping[NestedKey, float] = 0.0,
        critic_coeff: float = 1.0,
        samples_mc_entropy: int = 1,
    ) -> None:
        actor_network, critic_network = self._resolve_networks(actor_network, critic_network, actor, critic)
        if actor_network is None:
            raise TypeError("Missing positional argument actor_network.")
        if not functional and delay_value:
            raise RuntimeError(
                "delay_value and ~functional are incompatible, as delayed value currently relies on functional calls."
            )
        super().__init__(
            actor_network,
            critic_network,
            functional=functional,
            reduction=reduction,
            loss_critic_type=loss_critic_type,
            separate_losses=separate_losses,
            delay_critic=delay_value,
        )
        self._refuse_deprecated_arguments(gamma, advantage=advantage_key, value_target=value_target_key)
        self.delay_value = delay_value
        self.samples_mc_entropy = samples_mc_entropy
        self.register_coeff_buffer("clip_value", clip_value)
        # ours alone (TorchRL's ReinforceLoss has neither): buffers, so that they follow .to(device)
        # and schedulers, but not persistent, so that state_dict() keys are TorchRL's and a
        # checkpoint loads strictly into either class
        entropy_coeff, self._entropy_coeff_map = check_entropy_coeff(entropy_coeff)
        self.register_buffer("entropy_coeff", torch.tensor(float(entropy_coeff)), persistent=False)
        # a config flag, not a test of the buffer: no data-dependent branch under torch.compile
        self.entropy_bonus = bool(entropy_coeff != 0 or self._entropy_coeff_map)
        self.register_buffer("critic_coeff", torch.tensor(float(critic_coeff)), persistent=False)
        self.value_type = self._default_value_type()

    def _default_value_type(self):
        return MonteCarloReturn if self.critic_network is None else self.default_value_estimator

    def _check_enum_estimator(self, value_type) -> None:
        if self.critic_network is None:
            raise NotImplementedError(
                f"{value_type.name} bootstraps from V(s): build the ReinforceLoss with a critic_network, or use MonteCarloReturn"
            )

    def _default_out_keys(self) -> list:
        keys = [self.loss_names["actor"]]
        if self.critic_network is not None:
            keys.append(self.loss_names["critic"])
        return keys + (self._entropy_out_keys() if self.entropy_bonus else [])

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        advantage = self._advantage(tensordict)  # estimates stay in the input, as in TorchRL
        batch_shape = advantage.shape[:-1]
        tensordict = tensordict.copy()
        log_prob, dist, trunk_output = self._log_prob_and_trunk(tensordict, need_dist=self.entropy_bonus)
        # a composite action: the heads' joint log-probability (per agent for grouped heads)
        log_prob = sum_heads(log_prob, batch_shape)
        if log_prob.shape == batch_shape:
            log_prob = log_prob.unsqueeze(-1)
        out = TensorDict({"loss_actor": -log_prob * advantage.detach()}, batch_size=[])
        if self.entropy_bonus:
            self._add_entropy(out, dist, batch_shape)
        if self.critic_network is not None:
            self._add_critic_loss(out, tensordict, trunk_output)
        return self._reduce_losses(out, tensordict)

"""REINFORCE (Williams 1992): the Monte-Carlo policy gradient, critic optional."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torchrl.objectives.utils import ValueEstimators, dispatch_value_estimator, distance_loss
from torchrl.objectives.value import ValueEstimatorBase

from pg_modules.advantages import MonteCarloReturn
from pg_modules.objectives.common import PolicyGradientLoss

__all__ = ["ReinforceLoss"]


class ReinforceLoss(PolicyGradientLoss):
    """REINFORCE loss: ``-log pi(a_t|s_t) * A_t`` with ``A_t`` from a Monte-Carlo return.

    Unlike :class:`torchrl.objectives.ReinforceLoss`, the critic is optional: without
    one this is the classical algorithm (return, reward-to-go, discounting, constant
    baselines through :class:`~pg_modules.advantages.MonteCarloReturn`); with one, the
    critic ``V(s)`` is the learned baseline, regressed on the Monte-Carlo return
    (``loss_critic``). The stored ``action`` is scored under the current parameters
    (never resampled). As in TorchRL, an ``advantage`` already in the input is used
    as it is (the estimator is then skipped); otherwise :attr:`value_estimator`
    computes it. It is always treated as a constant.

    Args:
        actor_network: a probabilistic actor (e.g. from :mod:`pg_modules.modules`).
        critic_network: optional ``V(s)`` operator writing ``"state_value"``.

    Keyword Args:
        entropy_coeff: weight of the entropy bonus (``loss_entropy = -c * H``); 0 turns it off.
        critic_coeff: weight of ``loss_critic``.
        loss_critic_type: ``"l2"``, ``"l1"`` or ``"smooth_l1"``.
        functional: functionalise the networks, as TorchRL losses do.
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"`` (keeps the batch shape).

    The default value estimator is :class:`~pg_modules.advantages.MonteCarloReturn`
    (gamma 0.99, reward-to-go; with a critic, ``baseline="value"``). Change it with
    :meth:`make_value_estimator`, which also takes TorchRL's TD0/TD1/TDLambda/GAE when
    there is a critic.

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
        ['advantage_mean', 'entropy', 'loss_actor']
        >>> losses["loss_actor"].backward()
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys (same names and defaults as TorchRL's ReinforceLoss).

        Attributes:
            advantage: where the advantage is read (or written by the estimator). ``"advantage"``.
            value_target: the critic's regression target. ``"value_target"``.
            value: the critic's output. ``"state_value"``.
            action: the stored action, scored under the current policy. ``"action"``.
            reward, done, terminated: under ``"next"``, read by the value estimator.
        """

        advantage: NestedKey = "advantage"
        value_target: NestedKey = "value_target"
        value: NestedKey = "state_value"
        action: NestedKey = "action"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    default_value_estimator = MonteCarloReturn
    #: TorchRL estimators this loss accepts by enum (they all need a critic)
    SUPPORTED_VALUE_ESTIMATORS = (ValueEstimators.TD0, ValueEstimators.TD1, ValueEstimators.TDLambda, ValueEstimators.GAE)

    actor_network: TensorDictModule
    critic_network: TensorDictModule | None
    actor_network_params: TensorDictParams | None
    critic_network_params: TensorDictParams | None
    target_actor_network_params: TensorDictParams | None
    target_critic_network_params: TensorDictParams | None

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        critic_network: TensorDictModule | None = None,
        *,
        entropy_coeff: float = 0.0,
        critic_coeff: float = 1.0,
        loss_critic_type: str = "l2",
        functional: bool = True,
        reduction: str = "mean",
    ) -> None:
        if reduction not in ("none", "mean", "sum"):
            raise ValueError(f"reduction must be 'none', 'mean' or 'sum', got {reduction!r}")
        if loss_critic_type not in ("l1", "l2", "smooth_l1"):
            raise ValueError(f"loss_critic_type must be 'l1', 'l2' or 'smooth_l1', got {loss_critic_type!r}")
        self._functional = functional
        super().__init__()
        self._in_keys = None
        self.reduction = reduction
        self.loss_critic_type = loss_critic_type
        self.register_buffer("entropy_coeff", torch.tensor(float(entropy_coeff)))
        self.register_buffer("critic_coeff", torch.tensor(float(critic_coeff)))
        if functional:
            self.convert_to_functional(actor_network, "actor_network")
        else:
            self.actor_network = actor_network
        self.has_critic = critic_network is not None
        if functional and self.has_critic:
            self.convert_to_functional(critic_network, "critic_network")
        else:
            self.critic_network = critic_network

    @property
    def functional(self) -> bool:
        return self._functional

    def _set_in_keys(self) -> None:
        keys = [
            self.tensor_keys.action,
            ("next", self.tensor_keys.reward),
            ("next", self.tensor_keys.done),
            ("next", self.tensor_keys.terminated),
            *self.actor_network.in_keys,
        ]
        if self.has_critic:
            keys += [*self.critic_network.in_keys, *[("next", k) for k in self.critic_network.in_keys]]
        self._in_keys = list(dict.fromkeys(keys))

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
        keys = ["loss_actor"]
        if self.has_critic:
            keys.append("loss_critic")
        if self.entropy_coeff != 0:
            keys.append("loss_entropy")
        return keys + ["entropy", "advantage_mean"]

    @out_keys.setter
    def out_keys(self, values):  # LossModule's constructor assigns it
        pass

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = tensordict.copy()  # shallow: the caller's tensordict is never written
        advantage = tensordict.get(self.tensor_keys.advantage, None)
        if advantage is None:
            self.value_estimator(
                tensordict, params=self.critic_network_params if self.has_critic and self.functional else None
            )
            advantage = tensordict.get(self.tensor_keys.advantage)
        with self._params("actor_network"):
            dist = self.actor_network.get_dist(tensordict)
        action = tensordict.get(self.tensor_keys.action)
        log_prob = dist.log_prob(action)
        advantage = advantage.detach()
        if advantage.shape != log_prob.shape and advantage.shape[-1:] == (1,):
            advantage = advantage.squeeze(-1)
        out = TensorDict({"loss_actor": -log_prob * advantage}, batch_size=[])
        entropy = self._entropy(dist)
        if self.entropy_coeff != 0:
            out.set("loss_entropy", -self.entropy_coeff * entropy)
        if self.has_critic:
            out.set("loss_critic", self.critic_coeff * self.loss_critic(tensordict))
        metrics = {
            "entropy": self._reduce_loss(entropy.detach(), tensordict, reduction="mean"),
            "advantage_mean": self._reduce_loss(advantage, tensordict, reduction="mean"),
        }
        out = self._reduce_losses(out, tensordict)
        out.update(metrics)
        return out

    @staticmethod
    def _entropy(dist) -> torch.Tensor:
        """Exact entropy where the distribution has one, else ``-log pi(a~)`` of a fresh
        reparameterised sample (as TorchRL's PPO does), whose gradient is that of the entropy."""
        try:
            return dist.entropy()
        except NotImplementedError:
            return -dist.log_prob(dist.rsample())

    def loss_critic(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Unreduced ``d(V(s), value_target)`` of shape ``[*B]`` (the critic's loss)."""
        target = tensordict.get(self.tensor_keys.value_target, None)
        if target is None:
            raise KeyError(
                f"the critic needs a regression target at {self.tensor_keys.value_target!r}: "
                "run a value estimator first (MonteCarloReturn writes 'value_target')"
            )
        with self._params("critic_network"):
            value = self.critic_network(tensordict.select(*self.critic_network.in_keys)).get(self.tensor_keys.value)
        return distance_loss(target.detach(), value, loss_function=self.loss_critic_type).squeeze(-1)

    def make_value_estimator(self, value_type=None, **hyperparams):
        """Builds the estimator that fills in ``advantage`` and ``value_target``.

        ``value_type`` is ``None`` (our :class:`~pg_modules.advantages.MonteCarloReturn`,
        with ``baseline="value"`` when there is a critic), a
        :class:`~torchrl.objectives.value.ValueEstimatorBase` subclass or instance
        (ours or TorchRL's; the critic is passed as ``value_network`` unless given), or
        a :class:`~torchrl.objectives.utils.ValueEstimators` member among TD0, TD1,
        TDLambda and GAE, which need a critic. Others raise ``NotImplementedError``.

        Example:
            >>> from torch import nn
            >>> from torchrl.data import Categorical
            >>> from pg_modules.modules import categorical_actor
            >>> loss = ReinforceLoss(categorical_actor(nn.Linear(4, 2), Categorical(2)))
            >>> loss.make_value_estimator(gamma=0.5, reward_to_go=False).value_estimator.gamma
            tensor(0.5000)
        """
        if value_type is None:
            value_type = MonteCarloReturn
        if isinstance(value_type, ValueEstimatorBase):
            self._value_estimator = value_type
            self.value_type = type(value_type)
        elif isinstance(value_type, type) and issubclass(value_type, ValueEstimatorBase):
            if self.has_critic:
                hyperparams.setdefault("value_network", self.critic_network)
                if issubclass(value_type, MonteCarloReturn):
                    hyperparams.setdefault("baseline", "value")
            elif not issubclass(value_type, MonteCarloReturn):
                raise ValueError(f"{value_type.__name__} needs a critic: build the ReinforceLoss with critic_network")
            device = self._default_device
            if device is not None:
                hyperparams.setdefault("device", device)
            self._value_estimator = value_type(**hyperparams)
            self.value_type = value_type
        else:
            if not self.has_critic:
                raise NotImplementedError(
                    f"{value_type} bootstraps from V(s): build the ReinforceLoss with a critic_network, "
                    "or use MonteCarloReturn"
                )
            dispatch_value_estimator(self, value_type, supported=self.SUPPORTED_VALUE_ESTIMATORS, **hyperparams)
        self._forward_value_estimator_keys()
        return self

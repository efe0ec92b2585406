"""Action-value actor-critic (QAC): a policy gradient weighted by a SARSA-trained ``Q(s, a)``.

The lecture notes (ELEC96033, "Action-Value Actor Critic") call this algorithm "A2C";
here it is QAC, because TorchRL's (and the literature's) A2C weights the policy gradient
by an *advantage* ``A = G - V(s)`` from a state-value critic: that is
:class:`~pg_modules.objectives.A2CLoss`.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torch import distributions as D
from torchrl.objectives.utils import distance_loss
from torchrl.objectives.value import ValueEstimatorBase

from pg_modules.objectives.base import LOSS_NAMES, PolicyGradientLoss
from pg_modules.utils import with_params

__all__ = ["QActorCriticLoss", "SarsaTarget", "chosen_action_value", "action_probs"]


def chosen_action_value(action_value: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """``Q(s, a)`` ``[..., 1]`` from a discrete critic's ``Q(s, .)`` ``[..., n]`` and the stored
    action, an index (``[...]`` or ``[..., 1]``) or one-hot (``[..., n]``).

    Example:
        >>> q = torch.tensor([[1.0, 2.0, 3.0]])
        >>> chosen_action_value(q, torch.tensor([2])), chosen_action_value(q, torch.tensor([[0, 1, 0]]))
        (tensor([[3.]]), tensor([[2.]]))
    """
    if action.shape == action_value.shape:
        return (action_value * action.to(action_value.dtype)).sum(-1, keepdim=True)
    index = action.long()
    if index.shape == action_value.shape[:-1]:
        index = index.unsqueeze(-1)
    return action_value.gather(-1, index)


def action_probs(dist: D.Distribution, n_actions: int) -> torch.Tensor:
    """``pi(a|s)`` for every action, ``[..., n_actions]``, in the critic's action order.

    Example:
        >>> action_probs(D.Bernoulli(probs=torch.tensor([0.25])), 2)
        tensor([[0.7500, 0.2500]])
    """
    if isinstance(dist, D.Bernoulli):  # two actions, probs is P(index 1)
        return torch.stack([1 - dist.probs, dist.probs], -1)
    probs = getattr(dist, "probs", None)
    if probs is None or probs.shape[-1] != n_actions:
        raise NotImplementedError(
            f"the expectation of Q(s', .) needs the probabilities of the {n_actions} actions; "
            f"{type(dist).__name__} does not give them"
        )
    return probs


def _is_discrete(qvalue_network: TensorDictModule, keys) -> bool:
    """A discrete critic writes ``Q(s, .)`` at ``action_value``; a continuous one ``Q(s, a)``."""
    return keys.action_value in qvalue_network.out_keys


class SarsaTarget(ValueEstimatorBase):
    """SARSA's TD target ``r + gamma * (1 - terminated) * Q(s', a')``, written as ``value_target``.

    ``a'`` is the next stored action of the same trajectory. Where it is not in the batch
    (a batch's last step, truncations, padding marked by ``mask``), the current policy
    fills in: the expectation ``sum_a pi(a|s') Q(s', a)`` for a discrete critic (expected
    SARSA), a sample ``a' ~ pi(.|s')`` for a continuous one. Terminations cut the
    bootstrap. Computed without gradient. Reads ``[*B, T]`` batches (time is the dim
    named ``"time"``, else the last).

    Critics: a discrete one writes ``Q(s, .)`` (``[..., n_actions]``) at ``action_value``
    (TorchRL's ``ValueOperator(..., out_keys=["action_value"])``); any other is
    continuous: it reads the action at ``action`` and writes ``Q(s, a)`` (``[..., 1]``) at
    ``state_action_value`` (``ValueOperator(..., in_keys=["observation", "action"])``).

    Args:
        gamma: discount factor.
        qvalue_network: the critic.
        actor_network: the policy, for the ``a'`` outside the batch.
        device: device of the buffers.

    Example:
        >>> from torch import nn
        >>> from torchrl.data import Categorical
        >>> from torchrl.modules import ValueOperator
        >>> from pg_modules.modules import categorical_actor
        >>> q = ValueOperator(nn.Linear(4, 2), in_keys=["observation"], out_keys=["action_value"])
        >>> sarsa = SarsaTarget(gamma=0.9, qvalue_network=q, actor_network=categorical_actor(nn.Linear(4, 2), Categorical(2)))
        >>> td = TensorDict({"observation": torch.randn(2, 3, 4), "action": torch.randint(2, (2, 3)),
        ...     "next": {"observation": torch.randn(2, 3, 4), "reward": torch.ones(2, 3, 1),
        ...              "done": torch.zeros(2, 3, 1, dtype=torch.bool),
        ...              "terminated": torch.ones(2, 3, 1, dtype=torch.bool)}}, [2, 3])
        >>> sarsa(td)["value_target"].squeeze(-1)  # every step terminal: the reward alone
        tensor([[1., 1., 1.],
                [1., 1., 1.]])
    """

    @dataclass
    class _AcceptedKeys(ValueEstimatorBase._AcceptedKeys):
        """TorchRL's estimator keys, plus ``action`` (the stored action), ``action_value``
        (a discrete critic's output), ``state_action_value`` (a continuous critic's) and
        ``mask`` (valid steps, ``("collector", "mask")``)."""

        action: NestedKey = "action"
        action_value: NestedKey = "action_value"
        state_action_value: NestedKey = "state_action_value"
        mask: NestedKey = ("collector", "mask")

    default_keys = _AcceptedKeys

    def __init__(
        self,
        *,
        gamma: float = 0.99,
        qvalue_network: TensorDictModule,
        actor_network: ProbabilisticTensorDictSequential,
        device: torch.device | None = None,
    ):
        super().__init__(value_network=qvalue_network, device=device)
        self.register_buffer("gamma", torch.tensor(float(gamma), device=self._device))
        self.__dict__["actor_network"] = actor_network  # not registered: the loss owns its parameters

    @classmethod
    def for_loss(cls, loss_module, **hyperparams):
        hyperparams.setdefault("qvalue_network", loss_module.qvalue_network)
        hyperparams.setdefault("actor_network", loss_module.actor_network)
        return cls(**hyperparams)

    def _q_inputs(self) -> list:
        return [key for key in self.value_network.in_keys if key != self.tensor_keys.action]

    @property
    def in_keys(self):
        keys = self.tensor_keys
        state_keys = [*self._q_inputs(), *self.actor_network.in_keys]
        flags = [("next", key) for key in (keys.reward, keys.done, keys.terminated)]
        return list(dict.fromkeys([keys.action, *flags, *[("next", key) for key in state_keys]]))

    @property
    def out_keys(self):
        return [self.tensor_keys.value_target]

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase, *, params=None, target_params=None) -> TensorDictBase:
        """Writes ``value_target`` into ``tensordict`` (``[*B, T]``); ``Q(s', .)`` runs with
        ``target_params`` when given, else ``params`` (the critic's functional parameters)."""
        if not tensordict.batch_dims:
            raise RuntimeError("SarsaTarget reads [*B, T] batches: this one has no time dimension")
        keys = self.tensor_keys
        shape = tensordict.batch_size
        time_dim = self._get_time_dim(None, tensordict)
        done = tensordict.get(("next", keys.done)).reshape(shape)
        terminated = tensordict.get(("next", keys.terminated), None)
        terminated = done if terminated is None else terminated.reshape(shape)
        # a' = a_{t+1} where step t+1 continues the trajectory inside the batch
        in_batch = ~done
        in_batch.narrow(time_dim, shape[time_dim] - 1, 1).fill_(False)
        mask = tensordict.get(keys.mask, None)
        if mask is not None:
            in_batch &= mask.reshape(shape).bool().roll(-1, time_dim)
        next_action = tensordict.get(keys.action).roll(-1, time_dim)
        from_policy = ~in_batch & ~terminated
        q_next = self._next_value(
            tensordict.get("next"), next_action, from_policy, target_params if target_params is not None else params
        )
        reward = tensordict.get(("next", keys.reward))
        target = reward + self.gamma * (~terminated).reshape(q_next.shape).to(reward.dtype) * q_next
        tensordict.set(keys.value_target, target)
        return tensordict

    def _next_value(self, next_td, next_action, from_policy, params) -> torch.Tensor:
        """``Q(s', a')`` ``[*B, T, 1]``, ``a'`` from the policy at ``from_policy``."""
        keys, q = self.tensor_keys, self.value_network
        next_td = next_td.select(*self._q_inputs(), *self.actor_network.in_keys, strict=False)
        policy_td = next_td[from_policy] if from_policy.any() else None
        if not _is_discrete(q, keys):
            if policy_td is not None:
                next_action = next_action.clone()
                next_action[from_policy] = self.actor_network.get_dist(policy_td).sample().to(next_action.dtype)
            next_td.set(keys.action, next_action)
            with with_params(q, params):
                return q(next_td).get(keys.state_action_value)
        with with_params(q, params):
            q_all = q(next_td).get(keys.action_value)
        q_next = chosen_action_value(q_all, next_action)
        if policy_td is not None:
            probs = action_probs(self.actor_network.get_dist(policy_td), q_all.shape[-1])
            q_next[from_policy] = (probs * q_all[from_policy]).sum(-1, keepdim=True)
        return q_next


class QActorCriticLoss(PolicyGradientLoss):
    """Action-value actor-critic (QAC; the lecture notes' "A2C"): ``-log pi(a|s) * Q(s, a)``
    with ``Q`` trained by SARSA.

    * actor: ``loss_objective = -log pi(a|s) * Q(s, a)``, ``Q`` detached (the critic's
      estimate stands in for the return);
    * critic: ``loss_critic = critic_coeff * d(Q(s, a), r + gamma * Q(s', a'))``, the SARSA
      TD error ``delta = r + gamma Q(s', a') - Q(s, a)`` (``loss_critic_type="l2"``: the
      lecture's update ``theta += alpha * delta * grad Q`` is the gradient of
      ``delta^2 / 2``), with the target from :class:`SarsaTarget` (no gradient; ``a'`` the
      next stored action, the policy's expectation or sample where it is not in the
      batch; terminations cut the bootstrap), or from the input's ``value_target`` when
      there is one, or from another estimator set with :meth:`make_value_estimator`
      (e.g. :class:`~pg_modules.advantages.MonteCarloReturn`: ``Q`` then regresses on
      ``G_t``);
    * ``loss_entropy = -entropy_coeff * H(pi(.|s))`` when ``entropy_coeff`` is not ``0``.

    Where it sits in the gradient-variance story: REINFORCE weights ``grad log pi(a|s)``
    by the sampled return ``G_t``, unbiased but noisy (a sum of many random rewards).
    QAC weights it by ``Q(s, a)``, which averages over what follows ``(s, a)`` instead of
    sampling it: much lower variance, bought with bias, since the gradient is exact only
    insofar as the learned (and bootstrapped) ``Q`` equals ``Q_pi``. Without a baseline
    it keeps the variance that ``V(s)`` would remove; A2C's advantage ``Q - V`` is the
    next step of the story.

    Critics, as :class:`SarsaTarget`: a discrete one (a ``ValueOperator`` writing
    ``"action_value"``, ``[..., n_actions]``, indexed with the stored action, integer or
    one-hot) or a continuous one (reading ``["observation", "action"]``, writing
    ``"state_action_value"``, ``[..., 1]``); the loss tells them apart by the critic's
    ``out_keys`` (``tensor_keys.action_value`` present: discrete).

    Args:
        actor_network: a probabilistic actor.
        qvalue_network: the action-value critic.

    Keyword Args:
        gamma: discount of the SARSA target.
        loss_critic_type: ``"l2"`` (default), ``"l1"`` or ``"smooth_l1"``.
        critic_coeff: weight of ``loss_critic``.
        entropy_coeff: weight of the entropy bonus; ``0`` (default, the lecture's) writes none.
        samples_mc_entropy: samples of the entropy estimate without a closed form.
        separate_losses: critic parameters shared with the actor get no gradient from ``loss_critic``.
        delay_qvalue: bootstrap ``Q(s', a')`` from target parameters
            (``target_qvalue_network_params``, updated by a TorchRL target updater).
        reduction: ``"none"``, ``"mean"`` or ``"sum"``; ``None`` is ``"mean"``.
        functional: functionalise the networks.

    Example:
        >>> import torch
        >>> from torch import nn
        >>> from torchrl.data import Categorical
        >>> from torchrl.modules import ValueOperator
        >>> from pg_modules.modules import categorical_actor
        >>> actor = categorical_actor(nn.Linear(4, 2), Categorical(2))
        >>> q = ValueOperator(nn.Linear(4, 2), in_keys=["observation"], out_keys=["action_value"])
        >>> loss = QActorCriticLoss(actor, q, gamma=0.9)
        >>> td = TensorDict({"observation": torch.randn(2, 3, 4), "action": torch.randint(2, (2, 3)),
        ...     "next": {"observation": torch.randn(2, 3, 4), "reward": torch.ones(2, 3, 1),
        ...              "done": torch.zeros(2, 3, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(2, 3, 1, dtype=torch.bool)}}, [2, 3])
        >>> losses = loss(td)
        >>> sorted(losses.keys())  # the names of TorchRL's A2C and PPO losses
        ['loss_critic', 'loss_objective']
        >>> (losses["loss_objective"] + losses["loss_critic"]).backward()
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys.

        Attributes:
            action: the stored action. ``"action"``.
            action_value: a discrete critic's ``Q(s, .)``. ``"action_value"``.
            state_action_value: a continuous critic's ``Q(s, a)``. ``"state_action_value"``.
            value_target: the critic's target, read from the input when there (never
                recomputed), else written by the estimator on the loss's copy. ``"value_target"``.
            reward, done, terminated: under ``"next"``.
        """

        action: NestedKey = "action"
        action_value: NestedKey = "action_value"
        state_action_value: NestedKey = "state_action_value"
        value_target: NestedKey = "value_target"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    default_value_estimator = SarsaTarget
    SUPPORTED_VALUE_ESTIMATORS = ()  # TorchRL's estimators bootstrap from V(s), not Q(s', a')
    ESTIMATOR_KEYS = {
        key: key for key in ("value_target", "reward", "done", "terminated", "action", "action_value", "state_action_value")
    }
    loss_names = LOSS_NAMES["QActorCriticLoss"]
    critic_name = "qvalue_network"
    _schedulable_buffers = frozenset({"entropy_coeff", "critic_coeff"})
    _message_name = "QActorCriticLoss"

    qvalue_network: TensorDictModule
    qvalue_network_params: TensorDictParams | None
    target_qvalue_network_params: TensorDictParams | None

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        qvalue_network: TensorDictModule,
        *,
        gamma: float = 0.99,
        loss_critic_type: str = "l2",
        critic_coeff: float = 1.0,
        entropy_coeff: float = 0.0,
        samples_mc_entropy: int = 1,
        separate_losses: bool = False,
        delay_qvalue: bool = False,
        reduction: str | None = None,
        functional: bool = True,
    ) -> None:
        if actor_network is None or qvalue_network is None:
            raise TypeError("QActorCriticLoss needs an actor_network and a qvalue_network")
        if delay_qvalue and not functional:
            raise RuntimeError("delay_qvalue needs functional=True: the target parameters are functional ones")
        super().__init__(
            actor_network,
            qvalue_network,
            functional=functional,
            reduction=reduction,
            loss_critic_type=loss_critic_type,
            separate_losses=separate_losses,
            delay_critic=delay_qvalue,
        )
        self.delay_qvalue = delay_qvalue
        self.samples_mc_entropy = samples_mc_entropy
        self.register_buffer("gamma", torch.tensor(float(gamma)))
        self.register_coeff_buffer("entropy_coeff", float(entropy_coeff))
        # a config flag, not a test of the buffer: no data-dependent branch under torch.compile
        self.entropy_bonus = float(entropy_coeff) != 0
        self.register_coeff_buffer("critic_coeff", float(critic_coeff))

    def _extra_in_keys(self) -> list:
        critic_keys = self.qvalue_network.in_keys
        return [*critic_keys, *[("next", key) for key in critic_keys if key != self.tensor_keys.action]]

    def _default_out_keys(self) -> list:
        keys = [self.loss_names["actor"], self.loss_names["critic"]]
        return keys + (self._entropy_out_keys() if self.entropy_bonus else [])

    def _estimator_kwargs(self, value_type: type, hyperparams: dict) -> dict:
        """The loss's ``gamma``; the actor and the critic for :class:`SarsaTarget`. No
        ``value_network``: the critic is ``Q(s, a)``, not the ``V(s)`` estimators expect."""
        if "gamma" in inspect.signature(value_type).parameters:
            hyperparams.setdefault("gamma", float(self.gamma))
        if issubclass(value_type, SarsaTarget):
            hyperparams.setdefault("qvalue_network", self.qvalue_network)
            hyperparams.setdefault("actor_network", self.actor_network)
        return hyperparams

    def _estimate(self, tensordict: TensorDictBase) -> None:
        with self._params("actor_network"):  # pi(.|s') of the SARSA target: the current policy
            super()._estimate(tensordict)

    def _q_value(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``Q(s, a)`` ``[*B, 1]`` of the stored action, with gradient to the critic."""
        keys, q = self.tensor_keys, self.qvalue_network
        with self._params(self.critic_name):
            out = q(tensordict.select(*q.in_keys, strict=False))
        if _is_discrete(q, keys):
            return chosen_action_value(out.get(keys.action_value), tensordict.get(keys.action))
        return out.get(keys.state_action_value)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = tensordict.copy()
        target = tensordict.get(self.tensor_keys.value_target, None)
        if target is None:
            self._estimate(tensordict)
            target = tensordict.get(self.tensor_keys.value_target)
        q_value = self._q_value(tensordict)
        log_prob, dist = self._policy(tensordict, need_dist=self.entropy_bonus)
        critic_loss = distance_loss(target.detach(), q_value, loss_function=self.loss_critic_type)
        out = TensorDict(
            {
                self.loss_names["actor"]: -log_prob.unsqueeze(-1) * q_value.detach(),
                self.loss_names["critic"]: self.critic_coeff * critic_loss,
            },
            batch_size=[],
        )
        if self.entropy_bonus:
            self._add_entropy(out, dist)
        return self._reduce_losses(out, tensordict)

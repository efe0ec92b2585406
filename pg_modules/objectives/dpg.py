"""Deterministic policy gradients (DPG / DDPG): a drop-in for TorchRL's ``DDPGLoss``.

The lecture notes' DPG: a deterministic actor ``mu(s)`` trained to climb the critic,
``grad_theta Q(s, mu_theta(s)) = dQ/da * dmu/dtheta``, and a critic ``Q(s, a)`` trained on
``y = r + gamma * (1 - terminated) * Q'(s', mu'(s'))`` from replayed transitions, with target
networks ``Q'``, ``mu'`` that follow the trained ones by Polyak averaging
(:class:`torchrl.objectives.SoftUpdate`). DDPG (Lillicrap et al. 2016) is that algorithm with a
replay buffer, target networks and exploration noise: the same loss.
"""

from __future__ import annotations

import inspect
from copy import deepcopy
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams, unravel_key
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torch import nn
from torch.compiler import is_dynamo_compiling
from torchrl.modules import Actor, ValueOperator
from torchrl.modules.tensordict_module.actors import ActorCriticWrapper
from torchrl.objectives import SoftUpdate as TorchRLSoftUpdate
from torchrl.objectives.utils import ValueEstimators, _cache_values, distance_loss

from pg_modules.objectives.base import LOSS_NAMES, PolicyGradientLoss
from pg_modules.utils import with_params

__all__ = ["DPGLoss", "DDPGLoss", "SoftUpdate"]

#: the TensorDictModule classes whose forward is ``module(*inputs)`` written to one out-key
_PLAIN_MODULES = (TensorDictModule, ValueOperator, Actor)


def _plain(module) -> bool:
    """Whether ``module`` is a plain TensorDictModule (or ``ValueOperator`` / ``Actor``) from its
    in-keys to one out-key: no hooks, no keyword mapping, no spec projection. Calling
    ``module.module(*inputs)`` is then its forward without the tensordict round trip."""
    return (
        type(module) in _PLAIN_MODULES
        and len(module.out_keys) == 1
        and not module._forward_hooks
        and not module._forward_pre_hooks
        and getattr(module, "_kwargs", None) is None
        and not getattr(module, "safe", False)
    )


def _leaves(module: nn.Module, params: TensorDictBase):
    """``(module slot dict, name, param)`` for every leaf of ``params`` (a ``TensorDict`` or
    ``TensorDictParams`` laid out as ``module``), or ``None`` when the layouts differ."""
    td = getattr(params, "_param_td", params)
    if type(td) is not TensorDict:
        return None
    out = []
    for name, value in td._tensordict.items():
        if isinstance(value, TensorDictBase):
            child = module._modules.get(name)
            inner = None if child is None else _leaves(child, value)
            if inner is None:
                return None
            out.extend(inner)
        elif name in module._parameters:
            out.append((module._parameters, name, value))
        elif name in module._buffers:
            out.append((module._buffers, name, value))
        else:
            return None
    return out


def _runs_as_is(module: nn.Module, params: TensorDictBase) -> bool:
    """Whether ``module`` computes with ``params`` without a swap: each leaf is the module's own
    tensor, or (needing no gradient) a view of the same memory, as a loss's buffers are (its
    ``TensorDictParams`` wraps them in new tensor objects)."""
    leaves = _leaves(module, params)
    if leaves is None:
        return False
    for slots, name, value in leaves:
        current = slots[name]
        if current is value:
            continue
        if value.requires_grad or current is None or current.data_ptr() != value.data_ptr() or current.shape != value.shape:
            return False
    return True


class DPGLoss(PolicyGradientLoss):
    """The DDPG loss: :class:`torchrl.objectives.DDPGLoss`'s arguments, defaults, keys, outputs and numbers.

    * ``loss_actor = -Q(s, mu(s))``, the critic's parameters detached: its gradient reaches
      the actor only, through ``dQ/da`` (the deterministic policy gradient);
    * ``loss_value = d(Q(s, a), y)`` (``loss_function``: ``"l2"``, ``"l1"`` or ``"smooth_l1"``)
      with ``y`` from the value estimator, by default TD(0):
      ``y = r + gamma * (1 - terminated) * Q'(s', mu'(s'))`` on the target parameters
      (:class:`~pg_modules.advantages.TD0`, ``gamma=0.99``; TD1 and TD(lambda) are the other
      supported ones; set with :meth:`make_value_estimator`). Terminations cut the bootstrap,
      truncations (``done & ~terminated``) do not;
    * metrics, TorchRL's: ``pred_value``, ``target_value`` and ``td_error`` (batch-shaped,
      detached), ``pred_value_max``, ``target_value_max``. As TorchRL's, the squared TD error
      is also written into the input at ``tensor_keys.priority`` (``"td_error"``) for
      prioritized replay buffers, and ``priority_weight`` entries weight the reduction
      (``use_prioritized_weights``).

    Target parameters are TorchRL's (``target_actor_network_params``,
    ``target_value_network_params``): with ``delay_value`` (default) and ``delay_actor``
    (default off, as TorchRL) they are copies that :class:`~torchrl.objectives.SoftUpdate`
    (Polyak, ``tau``) or :class:`~torchrl.objectives.HardUpdate` move towards the trained
    ones; without, the target is the trained network itself (detached).

    Where it sits in the gradient-variance story: REINFORCE and the actor-critics weight
    ``grad log pi(a|s)`` by a sampled or estimated return; DPG differentiates the critic
    instead, so no likelihood ratio and no sampling of actions enter the gradient (the lowest
    variance of the family), and it needs continuous actions and a good ``dQ/da``. It is
    off-policy: the transitions come from a replay buffer, collected with exploration noise.

    Args:
        actor_network: a deterministic policy (e.g.
            :func:`~pg_modules.modules.deterministic_actor`, TorchRL's ``Actor``) writing the action.
        value_network: a ``Q(s, a)`` operator reading the actor's action and writing
            ``"state_action_value"`` (e.g. :func:`~pg_modules.modules.state_action_value_critic`).

    Keyword Args:
        loss_function: ``"l2"`` (default), ``"l1"`` or ``"smooth_l1"``.
        delay_actor: target actor parameters (default ``False``).
        delay_value: target critic parameters (default ``True``).
        gamma: deprecated, raises as in TorchRL (use ``make_value_estimator(gamma=...)``).
        separate_losses: critic parameters shared with the actor get no gradient from ``loss_value``.
        reduction: ``"none"`` (the batch shape), ``"mean"`` (default, ``None``) or ``"sum"``.
        use_prioritized_weights: ``"auto"`` (default: weight the reduction by the input's
            ``priority_weight`` when present), ``True`` or ``False``.

    Example:
        >>> import torch
        >>> from torch import nn
        >>> from torchrl.data import Bounded
        >>> from torchrl.objectives import SoftUpdate
        >>> from pg_modules.modules import deterministic_actor, state_action_value_critic
        >>> spec = Bounded(-2.0, 2.0, (1,))
        >>> actor = deterministic_actor(nn.Linear(3, 1), spec)
        >>> critic = state_action_value_critic(nn.Linear(3 + 1, 1))
        >>> loss = DPGLoss(actor, critic)
        >>> loss.make_value_estimator(gamma=0.98)  # doctest: +ELLIPSIS
        DPGLoss(...)
        >>> updater = SoftUpdate(loss, tau=0.005)
        >>> data = TensorDict({"observation": torch.randn(8, 3), "action": spec.rand((8,)),
        ...     "next": {"observation": torch.randn(8, 3), "reward": torch.randn(8, 1),
        ...              "done": torch.zeros(8, 1, dtype=torch.bool), "terminated": torch.zeros(8, 1, dtype=torch.bool)}}, [8])
        >>> losses = loss(data)
        >>> sorted(key for key in losses.keys() if key.startswith("loss_"))
        ['loss_actor', 'loss_value']
        >>> (losses["loss_actor"] + losses["loss_value"]).backward()
        >>> updater.step()  # target critic: 0.995 * target + 0.005 * critic
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys (TorchRL's ``DDPGLoss`` names and defaults).

        Attributes:
            state_action_value: the critic's output ``Q(s, a)``, also the estimator's ``value``
                key. ``"state_action_value"``.
            priority: where the squared TD error is written in the input. ``"td_error"``.
            reward, done, terminated: under ``"next"``, read by the value estimator.
            priority_weight: importance weights of a prioritized buffer. ``"priority_weight"``.
        """

        state_action_value: NestedKey = "state_action_value"
        priority: NestedKey = "td_error"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        priority_weight: NestedKey = "priority_weight"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator: ValueEstimators = ValueEstimators.TD0
    SUPPORTED_VALUE_ESTIMATORS = (ValueEstimators.TD0, ValueEstimators.TD1, ValueEstimators.TDLambda)
    #: estimator key -> ``tensor_keys`` attribute (TorchRL's DDPG forwarding)
    ESTIMATOR_KEYS = {"value": "state_action_value", "reward": "reward", "done": "done", "terminated": "terminated"}
    loss_names = LOSS_NAMES["DPGLoss"]
    critic_name = "value_network"
    _message_name = "DDPGLoss"
    #: TorchRL's output order (``td_error`` is written too, as TorchRL does, outside ``out_keys``)
    DEFAULT_OUT_KEYS = ("loss_actor", "loss_value", "pred_value", "target_value", "pred_value_max", "target_value_max")

    actor_network: TensorDictModule
    value_network: TensorDictModule
    actor_network_params: TensorDictParams
    value_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: TensorDictModule,
        value_network: TensorDictModule,
        *,
        loss_function: str = "l2",
        delay_actor: bool = False,
        delay_value: bool = True,
        gamma: float | None = None,
        separate_losses: bool = False,
        reduction: str | None = None,
        use_prioritized_weights: str | bool = "auto",
    ) -> None:
        super().__init__(
            actor_network,
            value_network,
            functional=True,
            reduction=reduction,
            loss_critic_type=loss_function,
            separate_losses=separate_losses,
            delay_actor=delay_actor,
            delay_critic=delay_value,
        )
        self._refuse_deprecated_arguments(gamma)
        self.loss_function = loss_function
        self.delay_actor = delay_actor
        self.delay_value = delay_value
        self.use_prioritized_weights = use_prioritized_weights
        # Q(s', mu(s')) in one module, the estimators' value network (TorchRL's wiring: target
        # parameters {"module": {"0": actor, "1": critic}})
        self.__dict__["actor_critic"] = ActorCriticWrapper(self.actor_network, self.value_network)
        self.actor_in_keys = list(actor_network.in_keys)
        self.value_exclusive_keys = set(self.value_network.in_keys) - (set(self.actor_in_keys) | set(self.actor_network.out_keys))
        # the lean path (module(*tensors), no tensordicts; the critic frozen instead of swapped
        # for detached parameters in the actor loss) needs plain modules and no shared weights
        actor_storage = {p.data_ptr() for p in self.actor_network_params.values(True, True)}
        critic_leaves = list(self.value_network_params.values(True, True))
        self.__dict__["_lean"] = (
            _plain(self.actor_network)
            and _plain(self.value_network)
            and not any(p.data_ptr() in actor_storage for p in critic_leaves)
        )

    # ------------------------------------------------------------------ keys
    def _set_in_keys(self) -> None:
        """TorchRL's in-keys: flags and reward under ``"next"``, the actor's and the critic's
        inputs at ``s`` and ``s'``, ``priority_weight`` when it may be used (sorted as TorchRL)."""
        keys = self.tensor_keys
        in_keys = {
            unravel_key(("next", keys.reward)),
            unravel_key(("next", keys.done)),
            unravel_key(("next", keys.terminated)),
            *self.actor_in_keys,
            *[unravel_key(("next", key)) for key in self.actor_in_keys],
            *self.value_network.in_keys,
            *[unravel_key(("next", key)) for key in self.value_network.in_keys],
        }
        if self.use_prioritized_weights:
            in_keys.add(unravel_key(keys.priority_weight))
        self._in_keys = sorted(in_keys, key=str)

    def _default_out_keys(self) -> list:
        return list(self.DEFAULT_OUT_KEYS)

    # ------------------------------------------------------------ estimators
    def make_value_estimator(self, value_type=None, **hyperparams):
        """TD0 (default), TD1 or TDLambda (ours, TorchRL's hyperparameters), or an estimator class
        or instance; a ``ValueEstimators`` member or class gets ``Q(s', mu(s'))`` (the actor and
        the critic in one :class:`~torchrl.modules.ActorCriticWrapper`) as its value network."""
        if value_type is None or isinstance(value_type, (ValueEstimators, str)):
            hyperparams.setdefault("value_network", self.actor_critic)
        return super().make_value_estimator(value_type, **hyperparams)

    def _estimator_kwargs(self, value_type: type, hyperparams: dict) -> dict:
        accepts = inspect.signature(value_type).parameters
        if "value_network" in accepts or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in accepts.values()):
            hyperparams.setdefault("value_network", self.actor_critic)
        return hyperparams

    @property
    @_cache_values
    def _cached_target_params(self):
        """Target parameters of :attr:`actor_critic` (TorchRL's layout)."""
        actor = self.target_actor_network_params
        return TensorDict(
            {"module": {"0": actor, "1": self.target_value_network_params}},
            batch_size=actor.batch_size,
            device=actor.device,
        )

    @property
    @_cache_values
    def _cached_detached_value_params(self):
        return self.value_network_params.detach()

    def _target_module(self, name: str):
        """``(module, params)`` computing ``name``'s target network: a copy of the network whose
        parameters *are* the target tensors (so :func:`~pg_modules.utils.with_params` swaps
        nothing; SoftUpdate's in-place updates reach it), or the network itself when there are
        no target parameters (its detached values are its own, under ``no_grad``)."""
        network = getattr(self, name)
        if f"target_{name}_params" not in self._modules:
            return network, getattr(self, f"{name}_params")
        target = getattr(self, f"target_{name}_params")
        if is_dynamo_compiling():  # a compiled graph swaps the target parameters in (no copy, no storage checks)
            return network, target
        copies = self.__dict__.setdefault("_cache_target_networks", {})  # dropped by .to() (LossModule._apply)
        copy = copies.get(name)
        if copy is False:  # a layout the copy cannot take: the target parameters are swapped in at each call
            return network, target
        if copy is None or not _runs_as_is(copy, target):
            copy = deepcopy(network)
            leaves = _leaves(copy, target)
            if leaves is None:
                copies[name] = False
                return network, target
            for slots, key, value in leaves:
                slots[key] = value  # the target tensor itself: in-place updates reach the copy
            copies[name] = copy
        return copy, target

    # --------------------------------------------------------------- losses
    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """``loss_actor``, ``loss_value`` and TorchRL's metrics for a batch of transitions
        (``[*B]``; TD1 / TD(lambda) read the last dim as time). Writes ``td_error`` into it."""
        loss_value, metadata = self.loss_value(tensordict)
        loss_actor, metadata_actor = self.loss_actor(tensordict)
        metadata.update(metadata_actor)
        return TensorDict({"loss_actor": loss_actor, "loss_value": loss_value, **metadata}, batch_size=[])

    def _run(self, module, inputs: dict, params=None) -> torch.Tensor:
        """``module`` on the tensors of ``inputs`` (the lean path), under ``params``."""
        if params is None or (not is_dynamo_compiling() and _runs_as_is(module, params)):
            return module.module(*[inputs[key] for key in module.in_keys])
        with with_params(module, params):
            return module.module(*[inputs[key] for key in module.in_keys])

    def loss_value(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        """``(loss_value, metrics)``: ``d(Q(s, a), y)`` reduced, ``y`` from the value estimator."""
        weights = self._maybe_get_priority_weight(tensordict)
        value, keys = self.value_network, self.tensor_keys
        if self._lean:
            # the batch's inputs detached, as TorchRL's copy is: a stored action that still requires
            # grad (an actor's output kept with its graph) must not send the critic's loss into the actor
            pred = self._run(value, {key: tensordict.get(key).detach() for key in value.in_keys}, self.value_network_params)
        else:
            td_copy = tensordict.select(*value.in_keys, strict=False).detach()
            with with_params(value, self.value_network_params):
                value(td_copy)
            pred = td_copy.get(keys.state_action_value)
        pred = pred.squeeze(-1)
        target = self._target_value(tensordict).squeeze(-1)
        loss = distance_loss(pred, target, loss_function=self.loss_function)
        td_error = (pred - target).pow(2).detach()
        if tensordict.device is not None:
            td_error = td_error.to(tensordict.device)
        tensordict.set(keys.priority, td_error, inplace=True)
        with torch.no_grad():
            metadata = {
                "td_error": td_error,
                "pred_value": pred.detach(),
                "target_value": target.detach(),
                "target_value_max": target.max(),
                "pred_value_max": pred.max(),
            }
        return self._reduce_loss(loss, tensordict=tensordict, weights=weights), metadata

    def _target_value(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The estimator's target. Where its value network is this loss's actor-critic, the
        loss computes ``Q'(s', mu'(s'))`` itself (target networks, no gradient) and hands it
        over as ``next_value``; any other estimator runs its own network with the target
        parameters (TorchRL's call)."""
        estimator = self.value_estimator
        if getattr(estimator, "value_network", None) is not self.actor_critic:
            return estimator.value_estimate(tensordict, target_params=self._cached_target_params)
        actor, actor_params = self._target_module("actor_network")
        critic, critic_params = self._target_module("value_network")
        next_td = tensordict.get("next")
        with torch.no_grad():
            if self._lean:
                inputs = {key: next_td.get(key) for key in {*actor.in_keys, *critic.in_keys} - set(actor.out_keys)}
                inputs[actor.out_keys[0]] = self._run(actor, inputs, actor_params)
                next_value = self._run(critic, inputs, critic_params)
            else:
                step = next_td.select(*actor.in_keys, *self.value_exclusive_keys, strict=False).copy()
                with with_params(actor, actor_params):
                    actor(step)
                with with_params(critic, critic_params):
                    critic(step)
                next_value = step.get(self.tensor_keys.state_action_value)
        return estimator.value_estimate(tensordict, next_value=next_value)

    def loss_actor(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        """``(loss_actor, {})``: ``-Q(s, mu(s))`` reduced, no gradient to the critic's parameters."""
        weights = self._maybe_get_priority_weight(tensordict)
        actor, value = self.actor_network, self.value_network
        if self._lean:
            inputs = {key: tensordict.get(key).detach() for key in (*self.actor_in_keys, *self.value_exclusive_keys)}
            inputs[actor.out_keys[0]] = self._run(actor, inputs, self.actor_network_params)
            q = self._frozen_critic(inputs)
        else:
            td_copy = tensordict.select(*self.actor_in_keys, *self.value_exclusive_keys, strict=False).detach()
            with with_params(actor, self.actor_network_params):
                td_copy = actor(td_copy)
            with with_params(value, self._cached_detached_value_params):
                td_copy = value(td_copy)
            q = td_copy.get(self.tensor_keys.state_action_value)
        return self._reduce_loss(-q.squeeze(-1), tensordict=tensordict, weights=weights), {}

    def _frozen_critic(self, inputs: dict) -> torch.Tensor:
        """``Q(s, mu(s))`` with the critic's parameters out of the graph: they stop requiring
        grad for this one forward (the same graph as detached copies give, without swapping
        them in and out; the lean path only, where the actor shares none of them)."""
        params = self.value_network_params
        if is_dynamo_compiling() or not _runs_as_is(self.value_network, params):
            return self._run(self.value_network, inputs, self._cached_detached_value_params)
        leaves = [p for p in params.values(True, True) if p.requires_grad]
        try:
            for p in leaves:
                p.requires_grad_(False)
            return self._run(self.value_network, inputs)
        finally:
            for p in leaves:
                p.requires_grad_(True)


#: TorchRL's name for the same loss
DDPGLoss = DPGLoss


class SoftUpdate(TorchRLSoftUpdate):
    """TorchRL's :class:`~torchrl.objectives.SoftUpdate` (Polyak averaging
    ``target = (1 - tau) * target + tau * source``), every parameter in one
    ``torch._foreach_lerp_`` call instead of a tensordict ``lerp_`` per network; the same
    arguments, parameters found and results.

    Example:
        >>> from torchrl.data import Bounded
        >>> from pg_modules.modules import deterministic_actor, state_action_value_critic
        >>> loss = DPGLoss(deterministic_actor(nn.Linear(3, 1), Bounded(-1.0, 1.0, (1,))),
        ...                state_action_value_critic(nn.Linear(4, 1)), delay_actor=True)
        >>> updater = SoftUpdate(loss, tau=0.5)
        >>> with torch.no_grad():
        ...     _ = loss.value_network_params["module", "module", "bias"].fill_(1.0)
        ...     _ = loss.target_value_network_params["module", "module", "bias"].fill_(0.0)
        >>> updater.step()
        >>> loss.target_value_network_params["module", "module", "bias"]
        tensor([0.5000])
    """

    def step(self) -> None:
        if not self.initialized:
            raise RuntimeError(f"{type(self).__name__} must be initialized (`init_()`) before calling step()")
        for name in self._target_names:  # TorchRL's step reads them (lazy parameters materialise)
            getattr(self.loss_module, name)
        sources, targets = [], []
        for key, source in self._sources.items(True, True):
            key = key if isinstance(key, tuple) else (key,)
            target = self._targets.get(("target_" + key[0], *key[1:]))
            if target.requires_grad:
                raise RuntimeError("the target parameter is part of a graph.")
            sources.append(source.data)
            targets.append(target.data)
        torch._foreach_lerp_(targets, sources, 1 - self.eps)

"""Lean collection policies: stand-ins a collector runs in place of an actor, with the same outputs.

:func:`collection_policy` returns a :class:`CategoricalSampler` for a :func:`~pg_modules.modules.actors.categorical_actor`
over integer actions, :func:`noisy_collection_policy` a :class:`GaussianExplorationSampler` for a
:func:`~pg_modules.modules.deterministic.deterministic_actor` with Gaussian noise; any other
policy is returned as it is. The stand-ins hold the actor (and the noise module), so the
parameters are the actor's; the losses keep using the actor.

Example:
    >>> import torch
    >>> from torch import nn
    >>> from torchrl.data import Categorical
    >>> from pg_modules.modules.actors import categorical_actor
    >>> type(collection_policy(categorical_actor(nn.Linear(4, 2), Categorical(2)))).__name__
    'CategoricalSampler'
"""

from __future__ import annotations

from typing import cast

import torch
from tensordict.nn import (
    InteractionType,
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictModuleBase,
    TensorDictSequential,
    interaction_type,
)
from tensordict.utils import NestedKey
from torch import distributions as D
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import Actor, AdditiveGaussianModule

from pg_modules.modules.deterministic import exploration_policy
from pg_modules.utils import shared_value_head, tensor_module

__all__ = [
    "CategoricalSampler",
    "is_lean_categorical",
    "collection_policy",
    "GaussianExplorationSampler",
    "noisy_collection_policy",
]


class CategoricalSampler(TensorDictModuleBase):
    """A :func:`~pg_modules.modules.actors.categorical_actor` (integer actions) for a collector, without the distribution object.

    Under ``ExplorationType.RANDOM`` it writes the actor's three entries (``logits``, the action,
    its log-probability) as ``torch.distributions.Categorical(logits=...)`` computes them: the
    draw of ``torch.multinomial(probs, 1, True)`` per row of the softmax (its own one-sample
    path, ``argmax(probs / q)`` with ``q ~ Exp(1)``: the same random numbers), the
    ``log_softmax`` of the drawn action (equal to the actor's up to float rounding). In any
    other exploration mode it calls the actor.

    Args:
        actor (ProbabilisticTensorDictSequential): a categorical actor (a ``ProbabilisticActor``, or one
            behind a shared trunk) that ``is_lean_categorical(actor, shared_trunk=True)`` accepts.
        value_head (TensorDictModule, optional): a critic's head on the actor's trunk output
            (:func:`~pg_modules.utils.shared_value_head`), run on it too: ``V(s)`` of every
            state the collector visits, written under the head's out key.

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Categorical
        >>> from torchrl.envs import ExplorationType, set_exploration_type
        >>> from pg_modules.modules.actors import categorical_actor
        >>> actor = categorical_actor(nn.Linear(4, 2), Categorical(2))
        >>> sampler = CategoricalSampler(actor)
        >>> with set_exploration_type(ExplorationType.RANDOM):
        ...     td = sampler(TensorDict({"observation": torch.zeros(3, 4)}, [3]))
        >>> sorted(td.keys())
        ['action', 'action_log_prob', 'logits', 'observation']
    """

    def __init__(self, actor: ProbabilisticTensorDictSequential, value_head: TensorDictModule | None = None):
        super().__init__()
        if not is_lean_categorical(actor, shared_trunk=True):
            raise ValueError("CategoricalSampler needs a categorical_actor with a Categorical (integer) action spec")
        self.actor = actor
        *modules, last = actor.module
        networks = cast(list[TensorDictModule], modules)
        probabilistic = cast(ProbabilisticTensorDictModule, last)
        # the networks in order, each on the previous one's output (a shared trunk, then the head)
        self.nets = nn.ModuleList(cast(nn.Module, params.module) for params in networks)
        self.in_key = networks[0].in_keys[0]
        self.net_out_keys = [params.out_keys[0] for params in networks]
        self.logits_key = self.net_out_keys[-1]
        self.action_key = probabilistic.dist_sample_keys[0]
        self.log_prob_key = probabilistic.log_prob_key
        self.default_interaction_type = probabilistic.default_interaction_type
        self.value_head = value_head
        self.value_net, self.value_key = None, None
        if value_head is not None:
            self.value_key = value_head.out_keys[0]
            self.value_net = tensor_module(value_head, self.value_key)
            if self.value_net is None or list(value_head.in_keys) != self.net_out_keys[:1] or len(networks) < 2:
                raise ValueError(f"value_head must be a plain module on the actor's trunk output {self.net_out_keys[0]!r}")
        self.in_keys = list(actor.in_keys)
        self.out_keys = list(actor.out_keys) + ([self.value_key] if value_head is not None else [])

    def forward(self, tensordict):
        if (interaction_type() or self.default_interaction_type) is not InteractionType.RANDOM:
            tensordict = self.actor(tensordict)
            return tensordict if self.value_head is None else self.value_head(tensordict)
        logits = tensordict.get(self.in_key)
        for index, net in enumerate(self.nets):
            if index:  # a trunk's output, which the actor writes too
                tensordict.set(self.net_out_keys[index - 1], logits)
                if index == 1 and self.value_net is not None:
                    tensordict.set(self.value_key, self.value_net(logits))
            logits = net(logits)
        # torch.distributions.Categorical(logits=logits)'s .logits (normalised), .probs, .sample()
        # and .log_prob(), with log_softmax for its logits - logsumexp (equal up to rounding)
        normalized = nn.functional.log_softmax(logits, dim=-1)
        # torch.multinomial(probs, 1)'s own one-sample path, without its checks: argmax(probs / q), q ~ Exp(1)
        probs = normalized.exp()
        action = (probs / torch.empty_like(probs).exponential_(1)).argmax(-1)
        log_prob = normalized.gather(-1, action.unsqueeze(-1)).squeeze(-1)
        tensordict.set(self.logits_key, logits)
        tensordict.set(self.action_key, action)
        tensordict.set(self.log_prob_key, log_prob)
        return tensordict


def is_lean_categorical(actor, *, shared_trunk: bool = False) -> bool:
    """Whether :class:`CategoricalSampler` reproduces ``actor`` exactly.

    Args:
        actor: any policy.
        shared_trunk: also accept the head of such an actor behind a shared trunk (plain
            ``TensorDictModule`` s in a chain before the distribution module, one key in and one out
            each, the last writing ``logits``), as the actor of an actor-critic with
            ``network.shared_trunk`` is built. The losses' categorical fast path runs one network
            and leaves a trunk to their own shared-trunk path, so they ask without it.

    Returns:
        ``True`` for a :func:`~pg_modules.modules.actors.categorical_actor` over integer actions
        (with ``shared_trunk``, also behind a trunk): ``torch.distributions.Categorical``,
        log-probabilities returned, no hooks, no per-module generator, one sample per call.

    Example:
        >>> from torchrl.data import Categorical, OneHot
        >>> from pg_modules.modules.actors import categorical_actor
        >>> is_lean_categorical(categorical_actor(nn.Linear(4, 2), Categorical(2)))
        True
        >>> is_lean_categorical(categorical_actor(nn.Linear(4, 2), OneHot(2)))
        False
    """
    if not isinstance(actor, ProbabilisticTensorDictSequential) or getattr(actor, "safe", False):
        return False
    if len(actor.module) != 2 and not (shared_trunk and len(actor.module) > 2):
        return False
    *modules, probabilistic = actor.module
    if not isinstance(probabilistic, ProbabilisticTensorDictModule) or any(
        type(params) is not TensorDictModule for params in modules
    ):
        return False
    networks = cast(list[TensorDictModule], modules)
    chained = all(later.in_keys[0] == earlier.out_keys[0] for earlier, later in zip(networks, networks[1:], strict=False))
    return (
        all(
            getattr(params, "_kwargs", None) is None
            and not (params._forward_hooks or params._forward_pre_hooks)
            and len(params.in_keys) == 1
            and len(params.out_keys) == 1
            for params in networks
        )
        and chained
        and not (actor._forward_hooks or actor._forward_pre_hooks)
        and list(networks[-1].out_keys) == ["logits"]
        and list(probabilistic.in_keys) == ["logits"]
        and probabilistic.distribution_class is D.Categorical
        and not probabilistic.distribution_kwargs
        and probabilistic.return_log_prob
        and probabilistic.num_samples is None
        and len(probabilistic.dist_sample_keys) == 1
        and getattr(probabilistic, "_generator", None) is None
        and getattr(probabilistic, "_generator_key", None) is None
    )


def collection_policy(actor, critic=None, value_key: NestedKey | None = "state_value"):
    """The policy a collector should run for a stochastic ``actor``.

    Args:
        actor: the policy the losses train.
        critic: the critic, if any. Where it shares the actor's trunk
            (:func:`~pg_modules.utils.shared_value_head`), the policy also writes its ``V(s)``
            for every collected state (the trunk's output through the critic's head, a small
            layer): an estimator run under ``set_skip_existing(True)`` on a batch collected with
            the current parameters then keeps those values instead of running the trunk again.
        value_key: the critic's output key (``None``: none to write, as for QAC's action-value critic).

    Returns:
        A :class:`CategoricalSampler` over ``actor`` where :func:`is_lean_categorical` says it
        reproduces it, else ``actor`` itself; followed by the critic's head where it shares the trunk.

    Example:
        >>> from torchrl.data import OneHot
        >>> from pg_modules.modules.actors import categorical_actor
        >>> actor = categorical_actor(nn.Linear(4, 2), OneHot(2))
        >>> collection_policy(actor) is actor
        True
    """
    shared = shared_value_head(actor, critic, value_key) if critic is not None else None
    value_head = cast(TensorDictModule, shared[1]) if shared is not None else None
    if is_lean_categorical(actor, shared_trunk=True):
        return CategoricalSampler(actor, value_head=value_head)
    return actor if value_head is None else TensorDictSequential(actor, value_head)


class GaussianExplorationSampler(TensorDictModuleBase):
    """``exploration_policy(actor, AdditiveGaussianModule)`` for a collector, without the two tensordict modules.

    The actor's network on the observation tensor, then the noise module's draws
    (``torch.normal(mean, std) * sigma``, clamped into the spec as its ``spec.project`` does).
    The noise module stays the source of the annealed ``sigma``. Noise only under
    ``ExplorationType.RANDOM`` (or none set).

    Args:
        actor (Actor): a one-input :func:`~pg_modules.modules.deterministic.deterministic_actor`.
        noise (AdditiveGaussianModule): its exploration noise.

    Example:
        >>> from tensordict import TensorDict
        >>> from pg_modules.modules.deterministic import deterministic_actor, exploration_noise
        >>> spec = Bounded(-1.0, 1.0, (2,))
        >>> actor, noise = deterministic_actor(nn.Linear(3, 2), spec), exploration_noise("gaussian", spec)
        >>> td = TensorDict({"observation": torch.randn(4, 3)}, [4])
        >>> _ = torch.manual_seed(0); lean = GaussianExplorationSampler(actor, noise)(td.clone())["action"]
        >>> _ = torch.manual_seed(0); full = exploration_policy(actor, noise)(td.clone())["action"]
        >>> torch.equal(lean, full)
        True
    """

    def __init__(self, actor: Actor, noise: AdditiveGaussianModule):
        super().__init__()
        self.actor, self.noise = actor, noise
        self.in_keys, self.out_keys = list(actor.in_keys), list(actor.out_keys)
        spec = noise.spec[noise.action_key]
        self.__dict__["_bounds"] = (spec.space.low, spec.space.high) if isinstance(spec, Bounded) else None

    def forward(self, tensordict):
        from torchrl.envs.utils import ExplorationType, exploration_type

        action = self.actor.module(tensordict.get(self.in_keys[0]))
        mode = exploration_type()
        if mode is ExplorationType.RANDOM or mode is None:
            noise = self.noise
            shape = action.shape
            action = action + torch.normal(mean=noise.mean.expand(shape), std=noise.std.expand(shape)) * noise.sigma
            if self._bounds is not None:
                low, high = self._bounds
                action = torch.clamp(action, low.expand_as(action), high.expand_as(action))
        tensordict.set(self.out_keys[0], action)
        return tensordict


def noisy_collection_policy(actor: TensorDictModuleBase, noise: TensorDictModuleBase | None) -> TensorDictModuleBase:
    """The policy a collector should run for a deterministic ``actor`` and its exploration ``noise``.

    Args:
        actor (TensorDictModuleBase): the deterministic actor.
        noise (TensorDictModuleBase or None): its exploration noise.

    Returns:
        A :class:`GaussianExplorationSampler` where it reproduces ``exploration_policy(actor, noise)``
        exactly (a plain one-input actor and TorchRL's Gaussian module on float means and stds),
        else that policy.

    Example:
        >>> from pg_modules.modules.deterministic import deterministic_actor, exploration_noise
        >>> spec = Bounded(-1.0, 1.0, (2,))
        >>> actor = deterministic_actor(nn.Linear(3, 2), spec)
        >>> type(noisy_collection_policy(actor, exploration_noise("gaussian", spec))).__name__
        'GaussianExplorationSampler'
    """
    lean = (
        isinstance(noise, AdditiveGaussianModule)
        and type(actor) is Actor
        and len(actor.in_keys) == 1
        and len(actor.out_keys) == 1
        and list(noise.out_keys) == list(actor.out_keys)
        and not (actor._forward_hooks or actor._forward_pre_hooks or noise._forward_hooks or noise._forward_pre_hooks)
        and not getattr(actor, "safe", False)
        and noise.mean.dtype.is_floating_point
        and noise.std.dtype.is_floating_point
    )
    return GaussianExplorationSampler(actor, noise) if lean else exploration_policy(actor, noise)

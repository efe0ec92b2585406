"""The one place that turns the ``network`` and ``head`` configs into actors and critics.

Config keys read (``cfg.get`` defaults for the optional ones):

* ``network``: ``name`` (:data:`NETWORKS`); ``hidden`` and ``activation`` for ``mlp``,
  ``hidden`` for ``karpathy`` / ``atari_cnn`` / ``nature_cnn``; ``shared_trunk`` (default
  ``false``, read by :func:`build_actor_critic` only).
* ``head``: ``name`` (:data:`~pg_modules.modules.actors.HEADS`); for ``gaussian``:
  ``sigma`` (default ``"learned"``), ``init_sigma`` (default ``1.0``), ``clip``
  (default ``true``: actions clipped into a ``Bounded`` spec).

Specs may be one env's (``env.observation_spec_unbatched["observation"]``,
``env.action_spec_unbatched``) or a batched env's (``env.observation_spec["observation"]``,
``env.action_spec``): the batch shape is read off the action spec (see
:func:`~pg_modules.modules.specs.unbatch_action_spec`) and stripped from the observation
spec. An observation spec may also be a ``Composite`` (``env.observation_spec``), whose
shape is the batch shape; a batched leaf observation spec without an action spec (a
``state_value`` critic) needs that form.

``precision`` (every builder; ``None`` or ``torch.float32``: plain float32 networks) is the
dtype the networks compute in, from
:func:`~pg_modules.modules.precision.resolve_precision`: for ``torch.bfloat16`` each
network (an actor's, a critic's, a shared trunk) is wrapped in
:class:`~pg_modules.modules.precision.Autocast`. Parameters and every tensor outside the
networks stay float32.

Example:
    >>> from omegaconf import OmegaConf
    >>> from torchrl.data import Categorical, Unbounded
    >>> net = OmegaConf.create({"name": "mlp", "hidden": [32], "activation": "tanh"})
    >>> head = OmegaConf.create({"name": "categorical"})
    >>> actor = build_actor(net, head, Unbounded((4,)), Categorical(2))
    >>> critic = build_critic(net, Unbounded((4,)))
    >>> batched = build_actor(net, head, Unbounded((8, 4)), Categorical(2, shape=(8,)))  # env.action_spec of 8 envs
    >>> cnn = OmegaConf.create({"name": "nature_cnn", "hidden": 512, "shared_trunk": True})
    >>> actor, critic = build_actor_critic(cnn, head, Unbounded((4, 84, 84)), Categorical(6), precision=torch.bfloat16)
    >>> type(actor.module[0].module).__name__  # the shared trunk, under bfloat16 autocast
    'Autocast'
"""

from __future__ import annotations

import math

import torch
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.data import Categorical, Composite, MultiCategorical, MultiOneHot, TensorSpec
from torchrl.modules import ActorValueOperator, ProbabilisticActor, ValueOperator

from pg_modules.modules.actors import DISCRETE_HEADS, HEAD_BUILDERS, gaussian_actor, head_output_features
from pg_modules.modules.critics import CRITIC_KINDS, action_value_critic, state_action_value_critic, value_critic
from pg_modules.modules.deterministic import deterministic_actor
from pg_modules.modules.networks import (
    POLICY_GAIN,
    VALUE_GAIN,
    ToFloat,
    atari_cnn,
    karpathy_net,
    mlp,
    nature_cnn,
    orthogonal_init_,
    orthogonal_mlp_,
    split_output_layer,
)
from pg_modules.modules.precision import autocast
from pg_modules.modules.specs import unbatch_action_spec

__all__ = [
    "NETWORKS",
    "CRITIC_KINDS",
    "build_network",
    "build_actor",
    "build_deterministic_actor",
    "build_critic",
    "build_actor_critic",
]

NETWORKS = ("mlp", "karpathy", "atari_cnn", "nature_cnn")
#: networks whose output layer is orthogonally initialised with a policy / value gain
#: (``output_gain`` of :func:`build_network`)
_GAIN_NETWORKS = ("nature_cnn",)


def build_network(cfg, observation_shape, out_features: int, *, output_gain: float = VALUE_GAIN) -> nn.Module:
    """A float32 network from ``cfg.name`` in :data:`NETWORKS` for one observation's shape.

    ``output_gain``: the orthogonal-init gain of the output layer of ``nature_cnn`` and of an
    ``mlp`` with ``init: orthogonal`` (:func:`build_actor` passes
    :data:`~pg_modules.modules.networks.POLICY_GAIN`, critics
    :data:`~pg_modules.modules.networks.VALUE_GAIN`); the other networks keep their own init
    (an ``mlp`` with ``init: default``: PyTorch's).

    Example:
        >>> from omegaconf import OmegaConf
        >>> net = build_network(OmegaConf.create({"name": "mlp", "hidden": [8], "activation": "relu"}), (4,), 2)
        >>> net(torch.zeros(3, 4)).shape
        torch.Size([3, 2])
    """
    if cfg.name == "mlp":
        net = mlp(math.prod(observation_shape), out_features, hidden=cfg.hidden, activation=cfg.activation)
        if cfg.get("init", "default") == "orthogonal":
            orthogonal_mlp_(net, output_gain)
        # frames (e.g. Pong's [1, 80, 80]) are flattened first
        return nn.Sequential(ToFloat(), nn.Flatten(-len(observation_shape)), net) if len(observation_shape) > 1 else net
    if cfg.name == "karpathy":
        return karpathy_net(out_features, hidden=cfg.hidden, in_shape=observation_shape)
    if cfg.name == "atari_cnn":
        return atari_cnn(out_features, in_shape=observation_shape, hidden=cfg.hidden)
    if cfg.name == "nature_cnn":
        return nature_cnn(out_features, in_shape=observation_shape, hidden=cfg.hidden, output_gain=output_gain)
    raise ValueError(f"network.name must be one of {NETWORKS}, got {cfg.name!r}")


def build_actor(
    network_cfg,
    head_cfg,
    observation_spec: TensorSpec,
    action_spec: TensorSpec,
    *,
    in_key: NestedKey = "observation",
    action_key: NestedKey = "action",
    log_prob_key: NestedKey | None = None,
    precision: torch.dtype | None = None,
) -> ProbabilisticActor:
    """Policy head ``head_cfg.name`` on its own ``network_cfg`` network.

    Reads ``in_key``, writes ``action_key`` and ``log_prob_key`` (``None``: TorchRL's
    default, ``"action_log_prob"`` for the action key ``"action"``). Specs: one env's or
    a batched env's; ``precision``: the network's compute dtype (module docstring).

    Example:
        >>> from omegaconf import OmegaConf
        >>> from torchrl.data import Bounded, Unbounded
        >>> net = OmegaConf.create({"name": "mlp", "hidden": [16], "activation": "tanh"})
        >>> head = OmegaConf.create({"name": "gaussian", "sigma": "learned", "init_sigma": 0.5})
        >>> actor = build_actor(net, head, Unbounded((3,)), Bounded(-2, 2, (1,)), log_prob_key="logp")
        >>> actor.out_keys[-2:]
        ['action', 'logp']
    """
    batch_shape, action_spec = _action_spec(action_spec, action_key)
    observation_shape = _observation_shape(observation_spec, in_key, batch_shape)
    out_features = _head_features(head_cfg, action_spec)
    net = autocast(build_network(network_cfg, observation_shape, out_features, output_gain=POLICY_GAIN), precision)
    return _head(head_cfg, net, action_spec, in_key=in_key, action_key=action_key, log_prob_key=log_prob_key)


def build_deterministic_actor(
    network_cfg,
    observation_spec: TensorSpec,
    action_spec: TensorSpec,
    *,
    in_key: NestedKey = "observation",
    action_key: NestedKey = "action",
    precision: torch.dtype | None = None,
):
    """DPG's ``mu(s)`` (:func:`~pg_modules.modules.deterministic.deterministic_actor`) on its own
    ``network_cfg`` network: ``action_dim`` outputs squashed into a ``Bounded`` spec. Specs: one
    env's or a batched env's; ``precision``: the network's compute dtype (module docstring).

    Example:
        >>> from omegaconf import OmegaConf
        >>> from torchrl.data import Bounded, Unbounded
        >>> net = OmegaConf.create({"name": "mlp", "hidden": [16], "activation": "relu"})
        >>> actor = build_deterministic_actor(net, Unbounded((3,)), Bounded(-2, 2, (1,)))
        >>> type(actor).__name__, actor.out_keys
        ('Actor', ['action'])
    """
    batch_shape, action_spec = _action_spec(action_spec, action_key)
    observation_shape = _observation_shape(observation_spec, in_key, batch_shape)
    _, one_spec = unbatch_action_spec(action_spec)
    net = autocast(build_network(network_cfg, observation_shape, one_spec.shape[-1], output_gain=POLICY_GAIN), precision)
    return deterministic_actor(net, one_spec, in_key, action_key=action_key)


def build_critic(
    network_cfg,
    observation_spec: TensorSpec,
    *,
    kind: str = "state_value",
    action_spec: TensorSpec | None = None,
    in_key: NestedKey = "observation",
    action_key: NestedKey = "action",
    out_key: NestedKey | None = None,
    precision: torch.dtype | None = None,
) -> ValueOperator:
    """Critic ``kind`` in :data:`CRITIC_KINDS` with its own ``network_cfg`` network (no weights shared).

    * ``"state_value"``: ``V(s)``, writes ``"state_value"`` ``[*B, 1]``.
    * ``"action_value"``: ``Q(s, .)`` over a discrete ``action_spec`` (``Categorical`` or
      ``OneHot``), writes ``"action_value"`` ``[*B, n]``.
    * ``"state_action_value"``: ``Q(s, a)`` on ``cat(observation, action)`` for a
      ``Bounded`` / ``Unbounded`` (or ``OneHot``) action, reading ``in_key`` and
      ``action_key``; writes ``"state_action_value"`` ``[*B, 1]``. Needs vector observations.

    ``out_key`` (``None``: the kind's own name) sets the key written. The Q critics
    need ``action_spec``; a ``state_value`` critic uses it, when given, only to find
    the batch dims of a batched observation spec. ``precision``: the network's compute
    dtype (module docstring).

    Example:
        >>> from omegaconf import OmegaConf
        >>> from torchrl.data import Bounded, Unbounded
        >>> net = OmegaConf.create({"name": "mlp", "hidden": [16], "activation": "tanh"})
        >>> q = build_critic(net, Unbounded((3,)), kind="state_action_value", action_spec=Bounded(-2, 2, (1,)))
        >>> q.in_keys, q.out_keys
        (['observation', 'action'], ['state_action_value'])
    """
    batch_shape = torch.Size()
    if action_spec is not None:
        batch_shape, action_spec = _action_spec(action_spec, action_key)
    observation_shape = _observation_shape(observation_spec, in_key, batch_shape)
    out_features, extra_in = _critic_features(kind, action_spec)
    if extra_in:
        if len(observation_shape) != 1:
            raise ValueError(
                f"kind=state_action_value concatenates observation and action: it needs vector observations, "
                f"got shape {observation_shape}"
            )
        observation_shape = (observation_shape[0] + extra_in,)
    net = autocast(build_network(network_cfg, observation_shape, out_features, output_gain=VALUE_GAIN), precision)
    return _critic(kind, net, in_key=in_key, action_key=action_key, out_key=out_key)


def build_actor_critic(
    network_cfg,
    head_cfg,
    observation_spec: TensorSpec,
    action_spec: TensorSpec,
    *,
    critic_kind: str = "state_value",
    in_key: NestedKey = "observation",
    action_key: NestedKey = "action",
    log_prob_key: NestedKey | None = None,
    critic_out_key: NestedKey | None = None,
    hidden_key: NestedKey = "hidden",
    precision: torch.dtype | None = None,
) -> tuple[ProbabilisticTensorDictSequential, TensorDictModuleBase]:
    """``(actor, critic)`` for ``head_cfg`` and ``critic_kind``, sharing a trunk if ``network_cfg.shared_trunk``.

    Without ``shared_trunk`` (the default): :func:`build_actor` and :func:`build_critic`,
    two networks. With it: one ``network_cfg`` network without its output layer (for
    ``mlp`` the hidden layers) writes ``hidden_key``; the actor's head is that network's
    output layer, the critic's a new ``nn.Linear`` (on ``cat(hidden, action)`` for
    ``state_action_value``). Both are parts of a TorchRL
    :class:`~torchrl.modules.ActorValueOperator`, returned as its
    ``get_policy_operator()`` and ``get_value_operator()``: their first module is the
    same trunk. A loss built with TorchRL's ``separate_losses=True`` then keeps the
    critic's gradient out of the trunk (the actor's loss alone trains it).

    ``precision`` (module docstring) applies to the two networks, or to the shared trunk:
    the two output layers on its float32 features stay float32 (one small matmul each).

    Example:
        >>> from omegaconf import OmegaConf
        >>> from torchrl.data import Categorical, Unbounded
        >>> net = OmegaConf.create({"name": "mlp", "hidden": [32, 32], "activation": "tanh", "shared_trunk": True})
        >>> actor, critic = build_actor_critic(net, OmegaConf.create({"name": "categorical"}), Unbounded((4,)), Categorical(2))
        >>> actor.module[0] is critic.module[0]
        True
    """
    if not network_cfg.get("shared_trunk", False):
        actor = build_actor(
            network_cfg,
            head_cfg,
            observation_spec,
            action_spec,
            in_key=in_key,
            action_key=action_key,
            log_prob_key=log_prob_key,
            precision=precision,
        )
        critic = build_critic(
            network_cfg,
            observation_spec,
            kind=critic_kind,
            action_spec=action_spec,
            in_key=in_key,
            action_key=action_key,
            out_key=critic_out_key,
            precision=precision,
        )
        return actor, critic
    batch_shape, action_spec = _action_spec(action_spec, action_key)
    observation_shape = _observation_shape(observation_spec, in_key, batch_shape)
    out_features, extra_in = _critic_features(critic_kind, action_spec)
    actor_outputs = _head_features(head_cfg, action_spec)
    net = build_network(network_cfg, observation_shape, actor_outputs, output_gain=POLICY_GAIN)
    trunk, actor_layer = split_output_layer(net)
    critic_layer = nn.Linear(actor_layer.in_features + extra_in, out_features)
    if network_cfg.name in _GAIN_NETWORKS or network_cfg.get("init") == "orthogonal":
        orthogonal_init_(critic_layer, VALUE_GAIN)
    operator = ActorValueOperator(
        TensorDictModule(autocast(trunk, precision), in_keys=[in_key], out_keys=[hidden_key]),
        _head(head_cfg, actor_layer, action_spec, in_key=hidden_key, action_key=action_key, log_prob_key=log_prob_key),
        _critic(critic_kind, critic_layer, in_key=hidden_key, action_key=action_key, out_key=critic_out_key),
    )
    policy = operator.get_policy_operator()
    if isinstance(action_spec, Composite):  # TorchRL's operator keeps a composite head's distribution only as a plain sequence
        trunk_module, heads = operator.module[0], operator.module[1]
        policy = ProbabilisticTensorDictSequential(trunk_module, *heads.module, return_composite=True)
    return policy, operator.get_value_operator()


# ----------------------------------------------------------------------------- helpers
def _action_spec(action_spec: TensorSpec, action_key: NestedKey) -> tuple[torch.Size, TensorSpec]:
    """(batch shape, the action's spec) of an action spec, batched or not: a leaf, or a
    ``Composite`` of several parts (a gymnasium ``Dict`` action space: one head per part).

    A ``Composite`` (``env.full_action_spec``, or ``env.action_spec`` of a ``Dict`` action
    space) says the batch shape: its own. A leaf's is inferred
    (:func:`~pg_modules.modules.specs.unbatch_action_spec`), which cannot tell a ``Box``
    of shape ``(2, 2)`` from two envs' ``(2,)``: a ``Composite`` can."""
    if not isinstance(action_spec, Composite):
        batch_shape, _ = unbatch_action_spec(action_spec)
        return batch_shape, action_spec
    batch_shape = action_spec.shape
    if action_key in action_spec.keys(True):
        action_spec = action_spec[action_key]
    if isinstance(action_spec, Composite):  # several actions: each part is checked as one
        parts = list(action_spec.keys(True, True))
        if not parts:
            raise ValueError("the action spec is an empty Composite: no action to act in")
        for part in parts:
            _check_event_shape(action_spec[part], batch_shape, part)
        return batch_shape, action_spec
    _check_event_shape(action_spec, batch_shape, action_key)
    return batch_shape, action_spec


def _check_event_shape(spec: TensorSpec, batch_shape: torch.Size, key: NestedKey) -> None:
    """One line naming the space when an action is not what a head produces: a scalar index
    (``Categorical``), a vector (``OneHot``, float ``Bounded`` / ``Unbounded``)."""
    if isinstance(spec, (MultiOneHot, MultiCategorical)):
        nvec = [int(n) for n in spec.nvec] if hasattr(spec, "nvec") else None
        raise ValueError(
            f"action {key!r}: a MultiDiscrete action space ({type(spec).__name__}, nvec {nvec}) is not supported: "
            "the heads sample one Categorical / OneHot action or a float vector (a Dict action space of Discrete parts "
            "gets one head per part)"
        )
    event_shape = tuple(spec.shape[len(batch_shape) :])
    if tuple(spec.shape[: len(batch_shape)]) != tuple(batch_shape):
        raise ValueError(
            f"action {key!r}: spec shape {tuple(spec.shape)} does not start with the batch shape {tuple(batch_shape)}"
        )
    expected_ndim = 0 if isinstance(spec, Categorical) else 1
    if len(event_shape) != expected_ndim:
        raise ValueError(
            f"action {key!r}: a {type(spec).__name__} action of shape {event_shape} is not supported: the heads "
            f"act in a {'scalar index' if expected_ndim == 0 else 'vector of shape (n,)'}; flatten the action space"
        )


def _observation_shape(observation_spec: TensorSpec, in_key: NestedKey, batch_shape: torch.Size) -> tuple[int, ...]:
    """One observation's shape: ``observation_spec``'s without the leading ``batch_shape``."""
    if isinstance(observation_spec, Composite):
        if in_key not in observation_spec.keys(True):
            leaves = list(observation_spec.keys(True, True))
            raise ValueError(
                f"the observation spec has no {in_key!r} entry but {leaves} (a gymnasium Dict observation space): "
                f"the networks read one observation tensor; concatenate the entries into one "
                f"(torchrl.envs.CatTensors(in_keys={leaves}, out_key={in_key!r}), or gymnasium's FlattenObservation) "
                "or pass in_key"
            )
        batch_shape, observation_spec = observation_spec.shape, observation_spec[in_key]
    shape = tuple(observation_spec.shape)
    if shape[: len(batch_shape)] != tuple(batch_shape):
        raise ValueError(
            f"the action spec is batched {tuple(batch_shape)} but the observation spec has shape {shape}: "
            "pass both specs of one env (*_spec_unbatched) or both of the batched env"
        )
    return shape[len(batch_shape) :]


def _critic_features(kind: str, action_spec: TensorSpec | None) -> tuple[int, int]:
    """(network outputs, action features concatenated to the input) of a critic ``kind``."""
    if kind not in CRITIC_KINDS:
        raise ValueError(f"critic kind must be one of {CRITIC_KINDS}, got {kind!r}")
    if kind == "state_value":
        return 1, 0
    if action_spec is None:
        raise ValueError(f"a {kind} critic needs the action_spec")
    if isinstance(action_spec, Composite):
        raise ValueError(
            f"a {kind} critic of a composite action ({list(action_spec.keys(True, True))}) is not supported: "
            "use kind='state_value'"
        )
    _, action_spec = unbatch_action_spec(action_spec)
    if kind == "action_value":
        if action_spec.domain != "discrete":
            raise ValueError(f"an action_value critic has one output per discrete action; got {type(action_spec).__name__}")
        return int(action_spec.space.n), 0
    if isinstance(action_spec, Categorical):
        raise ValueError("a state_action_value critic concatenates the action: use kind='action_value' for Categorical actions")
    return 1, action_spec.shape[-1]


def _part_head(head_cfg, spec: TensorSpec) -> str:
    """The head of one part of a composite action: ``head.name`` where it fits the part,
    else ``categorical`` for a discrete part and ``gaussian`` for a continuous one."""
    discrete = spec.domain == "discrete"
    if (head_cfg.name in DISCRETE_HEADS) == discrete:
        return head_cfg.name
    return "categorical" if discrete else "gaussian"


def _parts(head_cfg, action_spec: Composite) -> list[tuple[NestedKey, str, TensorSpec, int]]:
    """``(key, head, spec, network outputs)`` of each part of a composite action."""
    parts = []
    for key in action_spec.keys(True, True):
        spec = action_spec[key]
        head = _part_head(head_cfg, spec)
        parts.append((key, head, spec, head_output_features(head, spec, head_cfg.get("sigma", "learned"))))
    return parts


def _head_features(head_cfg, action_spec: TensorSpec) -> int:
    """Network outputs the head (or the composite action's heads together) needs."""
    if isinstance(action_spec, Composite):
        return sum(features for *_, features in _parts(head_cfg, action_spec))
    return head_output_features(head_cfg.name, action_spec, head_cfg.get("sigma", "learned"))


class SplitOutputs(nn.Module):
    """The network's last dim cut into consecutive chunks of ``sizes`` (one per head).

    Example:
        >>> [chunk.shape[-1] for chunk in SplitOutputs([2, 3])(torch.zeros(4, 5))]
        [2, 3]
    """

    def __init__(self, sizes):
        super().__init__()
        self.sizes = list(sizes)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return tuple(x.split(self.sizes, dim=-1))


def _composite_head(
    head_cfg, net: nn.Module, action_spec: Composite, *, in_key: NestedKey, log_prob_key: NestedKey | None = None, **_
) -> ProbabilisticTensorDictSequential:
    """One head per part of a composite action on one network: ``net``'s outputs are split
    (:class:`SplitOutputs`) into each part's ``("params", part, "net")``, from which the part's
    head (:func:`_part_head`) writes its action at the part's own key and ``<part>_log_prob``.
    The heads form one :class:`~tensordict.nn.ProbabilisticTensorDictSequential` whose
    ``get_dist`` is a :class:`~tensordict.nn.CompositeDistribution` (``return_composite``),
    as pg_modules' and TorchRL's A2C, PPO and Reinforce losses take it."""
    if log_prob_key is not None:
        raise ValueError("log_prob_key names one action's log-probability: a composite action has one per part")
    parts = _parts(head_cfg, action_spec)
    inputs = [unravel_key(("params", key, "net")) for key, *_ in parts]
    split = TensorDictModule(nn.Sequential(net, SplitOutputs([f for *_, f in parts])), in_keys=[in_key], out_keys=inputs)
    heads = [
        _head(head_cfg, nn.Identity(), spec, name=head, in_key=inp, action_key=key, params_key=unravel_key(("params", key)))
        for (key, head, spec, _), inp in zip(parts, inputs, strict=True)
    ]
    return ProbabilisticTensorDictSequential(split, *heads, return_composite=True)


def _head(
    head_cfg, net: nn.Module, action_spec: TensorSpec, name: str | None = None, **keys
) -> ProbabilisticTensorDictSequential:
    """The head ``name`` (default ``head_cfg.name``) on ``net``, or one per part of a composite action."""
    if isinstance(action_spec, Composite):
        return _composite_head(head_cfg, net, action_spec, **keys)
    name = head_cfg.name if name is None else name  # checked by head_output_features, which sized net
    if name == "gaussian":
        return gaussian_actor(
            net,
            action_spec,
            sigma=head_cfg.get("sigma", "learned"),
            init_sigma=head_cfg.get("init_sigma", 1.0),
            clip=head_cfg.get("clip", True),
            **keys,
        )
    return HEAD_BUILDERS[name](net, action_spec, **keys)


def _critic(kind: str, net: nn.Module, *, in_key: NestedKey, action_key: NestedKey, out_key: NestedKey | None) -> ValueOperator:
    out_key = kind if out_key is None else out_key
    if kind == "state_value":
        return value_critic(net, in_key, out_key=out_key)
    if kind == "action_value":
        return action_value_critic(net, in_key, out_key=out_key)
    return state_action_value_critic(net, (in_key, action_key), out_key=out_key)

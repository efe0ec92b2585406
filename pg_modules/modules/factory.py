"""The one place that turns the ``network`` and ``head`` configs into actors and critics.

Example:
    >>> from omegaconf import OmegaConf
    >>> from torchrl.data import Categorical, Unbounded
    >>> net = OmegaConf.create({"name": "mlp", "hidden": [32], "activation": "tanh"})
    >>> head = OmegaConf.create({"name": "categorical"})
    >>> actor = build_actor(net, head, Unbounded((4,)), Categorical(2))
    >>> critic = build_critic(net, Unbounded((4,)))
"""

from __future__ import annotations

import math

from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import ProbabilisticActor, ValueOperator

from pg_modules.modules.actors import HEAD_BUILDERS, head_output_features
from pg_modules.modules.critics import value_critic
from pg_modules.modules.networks import ToFloat, atari_cnn, karpathy_net, mlp

__all__ = ["NETWORKS", "build_network", "build_actor", "build_critic"]

NETWORKS = ("mlp", "karpathy", "atari_cnn")


def build_network(cfg, observation_shape, out_features: int) -> nn.Module:
    """A network from ``cfg.name`` in :data:`NETWORKS` for one observation's shape."""
    if cfg.name == "mlp":
        net = mlp(math.prod(observation_shape), out_features, hidden=cfg.hidden, activation=cfg.activation)
        # frames (e.g. Pong's [1, 80, 80]) are flattened first
        return nn.Sequential(ToFloat(), nn.Flatten(-len(observation_shape)), net) if len(observation_shape) > 1 else net
    if cfg.name == "karpathy":
        return karpathy_net(out_features, hidden=cfg.hidden, in_shape=observation_shape)
    if cfg.name == "atari_cnn":
        return atari_cnn(out_features, in_shape=observation_shape, hidden=cfg.hidden)
    raise ValueError(f"network.name must be one of {NETWORKS}, got {cfg.name!r}")


def build_actor(network_cfg, head_cfg, observation_spec: TensorSpec, action_spec: TensorSpec) -> ProbabilisticActor:
    """Policy head ``head_cfg.name`` on a ``network_cfg`` network.

    ``observation_spec`` and ``action_spec`` are one env's specs (no batch dims).
    """
    if head_cfg.name == "bernoulli" and int(action_spec.space.n) != 2:
        raise ValueError(f"head=bernoulli chooses between two actions; this env has {int(action_spec.space.n)}")
    sigma = head_cfg.get("sigma", "learned")
    out_features = head_output_features(head_cfg.name, action_spec, sigma)
    net = build_network(network_cfg, tuple(observation_spec.shape), out_features)
    if head_cfg.name == "gaussian":
        return HEAD_BUILDERS["gaussian"](net, action_spec, sigma=sigma, init_sigma=head_cfg.init_sigma)
    return HEAD_BUILDERS[head_cfg.name](net, action_spec)


def build_critic(network_cfg, observation_spec: TensorSpec) -> ValueOperator:
    """``V(s)`` critic with its own ``network_cfg`` network (no weights shared with the actor)."""
    return value_critic(build_network(network_cfg, tuple(observation_spec.shape), 1))

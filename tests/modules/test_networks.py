"""The Nature CNN: architecture, input scaling, init gains, shared trunk, config."""

import math

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torch import nn
from torchrl.data import Bounded, Categorical

from pg_modules.app.builders.modules import NETWORKS, build_actor, build_actor_critic, build_critic, build_network
from pg_modules.app.config import ConfigError
from pg_modules.app.config.validation import validate
from pg_modules.app.schemas.network import check_model
from pg_modules.modules import nature_cnn, split_output_layer
from pg_modules.modules.networks import POLICY_GAIN, VALUE_GAIN, FlattenBatch
from tests.helpers import compose_cfg

FRAMES = Bounded(0, 255, (4, 84, 84), dtype=torch.uint8)
CATEGORICAL = OmegaConf.create({"name": "categorical"})


def cfg(shared_trunk=True, hidden=512):
    return OmegaConf.create({"name": "nature_cnn", "hidden": hidden, "shared_trunk": shared_trunk})


def frames(*batch):
    return torch.randint(0, 256, (*batch, 4, 84, 84), dtype=torch.uint8)


def layers(net):
    return [m for m in net.modules() if isinstance(m, (nn.Conv2d, nn.Linear))]


def test_nature_cnn_architecture():
    net = nature_cnn(6)
    assert isinstance(net, FlattenBatch) and net.event_dims == 3
    conv1, conv2, conv3, fc, out = layers(net)
    assert (conv1.in_channels, conv1.out_channels, conv1.kernel_size, conv1.stride) == (4, 32, (8, 8), (4, 4))
    assert (conv2.in_channels, conv2.out_channels, conv2.kernel_size, conv2.stride) == (32, 64, (4, 4), (2, 2))
    assert (conv3.in_channels, conv3.out_channels, conv3.kernel_size, conv3.stride) == (64, 64, (3, 3), (1, 1))
    assert (fc.in_features, fc.out_features) == (3136, 512) and (out.in_features, out.out_features) == (512, 6)
    assert sum(isinstance(m, nn.ReLU) for m in net.modules()) == 4


def test_nature_cnn_scales_uint8_frames_and_flattens_batch_dims():
    net = nature_cnn(3)
    x = frames(2, 5)
    out = net(x)
    assert out.shape == (2, 5, 3) and out.dtype == torch.float32
    inner = net.module  # the same layers by hand on x / 255, one batch dim
    manual = x.reshape(10, 4, 84, 84).float() / 255
    for layer in list(inner[0])[1:] + list(inner)[1:]:
        manual = layer(manual)
    assert torch.allclose(out.reshape(10, 3), manual, atol=1e-6)
    assert torch.allclose(net(x.float()), out)  # float frames of 0..255 alike


def test_nature_cnn_orthogonal_init():
    net = nature_cnn(6, output_gain=POLICY_GAIN)
    *hidden, out = layers(net)
    for layer, gain in [*((layer, math.sqrt(2)) for layer in hidden), (out, POLICY_GAIN)]:
        w = layer.weight.flatten(1)
        rows, cols = w.shape
        gram = w @ w.T if rows <= cols else w.T @ w  # orthogonal rows (or columns), each of norm `gain`
        assert torch.allclose(gram, gain**2 * torch.eye(min(rows, cols)), atol=1e-4 * max(gain**2, 1))
        assert layer.bias.abs().max() == 0


def test_builders_pick_the_head_gains():
    actor = build_actor(cfg(shared_trunk=False), CATEGORICAL, FRAMES, Categorical(6))
    critic = build_critic(cfg(shared_trunk=False), FRAMES)
    policy_out, value_out = layers(actor)[-1], layers(critic)[-1]
    assert torch.allclose(policy_out.weight.norm(dim=1), torch.full((6,), POLICY_GAIN), atol=1e-5)
    assert torch.allclose(value_out.weight.norm(), torch.tensor(VALUE_GAIN), atol=1e-5)
    shared_actor, shared_critic = build_actor_critic(cfg(), CATEGORICAL, FRAMES, Categorical(6))
    policy_head, value_head = layers(shared_actor.module[1])[0], layers(shared_critic.module[1])[0]
    assert torch.allclose(policy_head.weight.norm(dim=1), torch.full((6,), POLICY_GAIN), atol=1e-5)
    assert torch.allclose(value_head.weight.norm(), torch.tensor(VALUE_GAIN), atol=1e-5) and value_head.bias.abs().max() == 0


def test_shared_trunk_splits_off_the_output_layer():
    net = nature_cnn(6)
    trunk, head = split_output_layer(net)
    x = frames(3)
    assert trunk(x).shape == (3, 512) and torch.equal(head(trunk(x)), net(x))
    actor, critic = build_actor_critic(cfg(), CATEGORICAL, FRAMES, Categorical(6))
    assert actor.module[0] is critic.module[0]
    td = critic(actor(TensorDict({"observation": frames(2, 3)}, [2, 3])))
    assert td["logits"].shape == (2, 3, 6) and td["state_value"].shape == (2, 3, 1)


def test_factory_and_config():
    assert "nature_cnn" in NETWORKS
    assert build_network(cfg(hidden=64), (4, 84, 84), 2)(frames(1)).shape == (1, 2)
    composed = compose_cfg("env=pong", "network=nature_cnn")
    assert dict(composed.network) == {"name": "nature_cnn", "hidden": 512, "shared_trunk": True}
    validate(composed)  # pixel frames: accepted
    atari = compose_cfg("env=pong", "network=nature_cnn", "env.backend=atari")
    check_model(atari)  # env=atari's backend (its 4x84x84 stacks)
    with pytest.raises(
        ConfigError, match=r"^network.name = 'nature_cnn': reads stacks of 84x84 Atari frames: use it with env=atari"
    ):
        validate(compose_cfg("network=nature_cnn"))  # CartPole's flat observations
    with pytest.raises(ConfigError, match=r"^network.hidden"):
        validate(compose_cfg("env=pong", "network=nature_cnn", "network.hidden=0"))

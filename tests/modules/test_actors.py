import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Bounded, Categorical
from torchrl.envs import ExplorationType, set_exploration_type

from pg_modules.modules import (
    BernoulliAction,
    atari_cnn,
    bernoulli_actor,
    categorical_actor,
    gaussian_actor,
    karpathy_net,
    tanh_normal_actor,
    value_critic,
)


def obs(*shape):
    return TensorDict({"observation": torch.randn(*shape)}, list(shape[:-1]))


def test_categorical_samples_indices_and_mode():
    net = nn.Linear(4, 3)
    actor = categorical_actor(net, Categorical(3))
    td = actor(obs(5, 7, 4))
    assert td["action"].shape == (5, 7) and td["action"].dtype == torch.int64
    assert td["action_log_prob"].shape == (5, 7)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        greedy = actor(obs(5, 4))
    torch.testing.assert_close(greedy["action"], greedy["logits"].argmax(-1))


def test_bernoulli_is_one_sigmoid_over_two_actions():
    net = nn.Linear(4, 1)
    actor = bernoulli_actor(net, Categorical(2))
    td = actor(obs(1000, 4))
    assert td["action"].shape == (1000,) and set(td["action"].unique().tolist()) <= {0, 1}
    p_up = torch.sigmoid(td["logits"].squeeze(-1))
    expected_logp = torch.where(td["action"] == 1, p_up.log(), (1 - p_up).log())
    torch.testing.assert_close(td["action_log_prob"], expected_logp)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        greedy = actor(obs(50, 4))
    torch.testing.assert_close(greedy["action"], (greedy["logits"].squeeze(-1) > 0).long())


def test_bernoulli_action_frequency_follows_sigmoid():
    dist = BernoulliAction(logits=torch.full((20000, 1), 1.0))
    assert abs(dist.sample().float().mean() - torch.sigmoid(torch.tensor(1.0))) < 0.02


@pytest.mark.parametrize("sigma", ["fixed", "learned", "state_dependent"])
def test_gaussian_sigma_modes(sigma):
    out = 4 if sigma == "state_dependent" else 2
    actor = gaussian_actor(nn.Linear(3, out), Bounded(-1, 1, (2,)), sigma=sigma, init_sigma=0.3)
    td = actor(obs(6, 3))
    assert td["action"].shape == (6, 2) and td["action_log_prob"].shape == (6,)
    if sigma != "state_dependent":
        torch.testing.assert_close(td["scale"], torch.full((6, 2), 0.3))
    learnable = {n for n, p in actor.named_parameters()}
    assert any("log_sigma" in n for n in learnable) == (sigma == "learned")
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = actor(obs(6, 3))
    torch.testing.assert_close(td["action"], td["loc"])


def test_tanh_normal_respects_bounds():
    actor = tanh_normal_actor(nn.Linear(3, 4), Bounded(-2.0, 2.0, (2,)))
    actions = actor(obs(500, 3))["action"]
    assert actions.abs().max() <= 2.0 and actions.abs().max() > 0.5


def test_networks_shapes_and_critic():
    assert sum(p.numel() for p in karpathy_net().parameters()) == 80 * 80 * 200 + 200 + 200 + 1
    frames = torch.zeros(2, 3, 1, 80, 80)
    assert karpathy_net(1)(frames).shape == (2, 3, 1)
    assert atari_cnn(2)(frames).shape == (2, 3, 2)
    critic = value_critic(nn.Linear(4, 1))
    assert critic(obs(2, 5, 4))["state_value"].shape == (2, 5, 1)


def test_bernoulli_needs_exactly_two_actions():
    from omegaconf import OmegaConf

    from pg_modules.modules import build_actor
    from torchrl.data import Unbounded

    net = OmegaConf.create({"name": "mlp", "hidden": [8], "activation": "tanh"})
    with pytest.raises(ValueError, match="two actions"):
        build_actor(net, OmegaConf.create({"name": "bernoulli"}), Unbounded((4,)), Categorical(3))


def test_mlp_flattens_frames():
    from omegaconf import OmegaConf

    from pg_modules.modules import build_actor
    from torchrl.data import Unbounded

    net = OmegaConf.create({"name": "mlp", "hidden": [8], "activation": "relu"})
    actor = build_actor(net, OmegaConf.create({"name": "bernoulli"}), Unbounded((1, 80, 80)), Categorical(2))
    frames = TensorDict({"observation": torch.rand(3, 1, 80, 80)}, [3])
    assert actor(frames)["action"].shape == (3,)

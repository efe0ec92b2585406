"""Composite action distributions (several heads) in the Reinforce, A2C and PPO losses.

Every number is checked against the heads' own torch.distributions, computed by hand:
the joint log-probability is the sum of the heads', PPO's ratio is the joint one, the
entropy term is the heads' entropies weighed by one coefficient or one per head, and
grouped (multi-agent) heads keep their agent dimension.
"""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import (
    CompositeDistribution,
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    set_composite_lp_aggregate,
)
from torch import distributions as d
from torch import nn

from pg_modules.objectives import A2CLoss, ClipPPOLoss, PPOLoss, ReinforceLoss

OBS, BATCH = 3, 32
MOVE, GRIP = ("action", "move"), ("action", "grip")


class _Heads(nn.Module):
    """obs -> (loc, scale) of a 2-d Normal move head and the logits of a 3-way grip head."""

    def __init__(self):
        super().__init__()
        self.net = nn.Linear(OBS, 2 + 2 + 3)

    def forward(self, observation):
        out = self.net(observation)
        return out[..., :2], nn.functional.softplus(out[..., 2:4]) + 0.1, out[..., 4:]


def composite_actor():
    module = TensorDictModule(
        _Heads(), ["observation"], [("params", "move", "loc"), ("params", "move", "scale"), ("params", "grip", "logits")]
    )
    sampler = ProbabilisticTensorDictModule(
        in_keys=["params"],
        out_keys=[MOVE, GRIP],
        distribution_class=CompositeDistribution,
        distribution_kwargs={
            "distribution_map": {"move": d.Normal, "grip": d.Categorical},
            "name_map": {"move": MOVE, "grip": GRIP},
        },
        return_log_prob=True,
    )
    return ProbabilisticTensorDictSequential(module, sampler)


def critic():
    return TensorDictModule(nn.Linear(OBS, 1), ["observation"], ["state_value"])


def batch(actor):
    """A batch the actor itself sampled, then an older policy's log-probabilities (shifted,
    so that PPO's ratio is not 1) and a random advantage."""
    torch.manual_seed(0)
    data = TensorDict({"observation": torch.randn(BATCH, OBS)}, [BATCH])
    with torch.no_grad(), set_composite_lp_aggregate(False):
        data = actor(data)
    data[("action", "move_log_prob")] = data[("action", "move_log_prob")] + 0.1 * torch.randn(BATCH, 2)
    data[("action", "grip_log_prob")] = data[("action", "grip_log_prob")] + 0.1 * torch.randn(BATCH)
    data["advantage"] = torch.randn(BATCH, 1)
    data["value_target"] = torch.randn(BATCH, 1)
    return data.exclude("params")


def heads(actor, data):
    """The current policy's head distributions on ``data``, by hand."""
    loc, scale, logits = actor.module[0].module(data["observation"])
    return d.Normal(loc, scale), d.Categorical(logits=logits)


def joint_log_prob(actor, data):
    move, grip = heads(actor, data)
    return move.log_prob(data[MOVE]).sum(-1) + grip.log_prob(data[GRIP])


@pytest.fixture(autouse=True)
def _no_aggregation():
    with set_composite_lp_aggregate(False):
        yield


@pytest.mark.parametrize("loss_class", [A2CLoss, ReinforceLoss])
def test_the_policy_term_scores_the_joint_action(loss_class):
    actor = composite_actor()
    loss = loss_class(actor, critic())
    data = batch(actor)
    out = loss(data)
    expected = -(joint_log_prob(actor, data) * data["advantage"].squeeze(-1)).mean()
    actor_term = "loss_objective" if loss_class is A2CLoss else "loss_actor"
    torch.testing.assert_close(out[actor_term], expected)
    out[actor_term].backward()
    grad = actor.module[0].module.net.weight.grad
    assert grad[:4].abs().sum() > 0 and grad[4:].abs().sum() > 0, "both heads learn"


@pytest.mark.parametrize("loss_class", [PPOLoss, ClipPPOLoss])
def test_ppo_ratio_is_the_joint_ratio(loss_class):
    actor = composite_actor()
    loss = loss_class(actor, critic(), entropy_bonus=False)
    assert loss.tensor_keys.sample_log_prob == [("action", "move_log_prob"), ("action", "grip_log_prob")]
    data = batch(actor)
    out = loss(data)
    old = data[("action", "move_log_prob")].sum(-1) + data[("action", "grip_log_prob")]  # Normal: one per dim
    ratio = (joint_log_prob(actor, data) - old).exp()
    advantage = data["advantage"].squeeze(-1)
    if loss_class is PPOLoss:
        expected = -(ratio * advantage).mean()
    else:
        expected = -torch.minimum(ratio * advantage, ratio.clamp(0.8, 1.2) * advantage).mean()
        assert 0 < float(out["clip_fraction"]) < 1, "the shifted log-probabilities must put some ratios outside the clip"
    torch.testing.assert_close(out["loss_objective"], expected)
    torch.testing.assert_close(out["kl_approx"], (old - joint_log_prob(actor, data)).mean())


def test_per_head_entropy_coefficients_weigh_each_head():
    actor = composite_actor()
    coefficients = {("action", "move_entropy"): 0.5, ("action", "grip_entropy"): 0.01}
    loss = ClipPPOLoss(actor, critic(), entropy_coeff=coefficients)
    data = batch(actor)
    out = loss(data)
    move, grip = heads(actor, data)
    torch.testing.assert_close(out["loss_entropy"], -(0.5 * move.entropy().sum(-1) + 0.01 * grip.entropy()).mean())
    torch.testing.assert_close(out["entropy"], (move.entropy().sum(-1) + grip.entropy()).mean())
    torch.testing.assert_close(out["composite_entropy", "action", "grip_entropy"], grip.entropy().unsqueeze(-1))
    with pytest.raises(KeyError, match="Missing entropy coeff for head"):
        ClipPPOLoss(actor, critic(), entropy_coeff={("action", "move_entropy"): 0.5})(data)


def test_one_entropy_coefficient_weighs_the_heads_sum():
    actor = composite_actor()
    out = A2CLoss(actor, critic(), entropy_coeff=0.2)(batch(actor))
    data = batch(actor)
    move, grip = heads(actor, data)
    torch.testing.assert_close(out["loss_entropy"], -0.2 * (move.entropy().sum(-1) + grip.entropy()).mean())


def test_a_stored_head_that_requires_grad_is_refused():
    actor = composite_actor()
    data = batch(actor)
    data[MOVE] = data[MOVE].requires_grad_()
    with pytest.raises(RuntimeError, match="requires grad"):
        A2CLoss(actor, critic())(data)


def test_grouped_heads_keep_the_agent_dimension():
    """MARL-style keys: one head per agent under ("agents", ...), advantage per agent."""
    agents = 4
    module = TensorDictModule(nn.Linear(OBS, 3), [("agents", "observation")], [("params", "agents", "grip", "logits")])
    sampler = ProbabilisticTensorDictModule(
        in_keys=["params"],
        out_keys=[("agents", "grip")],
        distribution_class=CompositeDistribution,
        distribution_kwargs={
            "distribution_map": {("agents", "grip"): d.Categorical},
            "name_map": {("agents", "grip"): ("agents", "grip")},
        },
        return_log_prob=True,
    )
    actor = ProbabilisticTensorDictSequential(module, sampler)
    torch.manual_seed(0)
    data = TensorDict({("agents", "observation"): torch.randn(BATCH, agents, OBS)}, [BATCH])
    with torch.no_grad():
        data = actor(data)
    data["advantage"] = torch.randn(BATCH, agents, 1)
    value = TensorDictModule(nn.Linear(OBS, 1), [("agents", "observation")], ["state_value"])
    data["value_target"] = torch.randn(BATCH, agents, 1)
    out = ClipPPOLoss(actor, value, reduction="none", entropy_bonus=False)(data.exclude("params"))
    assert out["loss_objective"].shape == (BATCH, agents)
    # the stored log-probabilities are the current policy's: ratio 1, the loss is -advantage per agent
    torch.testing.assert_close(out["loss_objective"], -data["advantage"].squeeze(-1))

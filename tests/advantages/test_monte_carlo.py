import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.modules import ValueOperator
from torchrl.objectives.value import GAE

from pg_modules.advantages import MonteCarloReturn
from tests.advantages.reference import mc_return_row, random_batch


def make_batch(shape=(3, 20), obs_dim=4, seed=0):
    reward, done, terminated, _ = random_batch(shape, seed=seed)
    f = lambda a, dt=torch.float32: torch.as_tensor(a, dtype=dt).unsqueeze(-1)  # noqa: E731
    # consecutive steps chain (next observation = following observation) except across
    # episode ends, where the next observation is the final one and a reset follows
    states = torch.randn(*shape[:-1], shape[-1] + 1, obs_dim)
    next_observation = states[..., 1:, :].clone()
    ends = torch.as_tensor(done)
    next_observation[ends] = torch.randn(int(ends.sum()), obs_dim)
    return TensorDict(
        {
            "observation": states[..., :-1, :],
            "next": {
                "observation": next_observation,
                "reward": f(reward),
                "done": f(done, torch.bool),
                "terminated": f(terminated, torch.bool),
            },
        },
        list(shape),
    )


def critic(obs_dim=4):
    return ValueOperator(nn.Linear(obs_dim, 1), in_keys=["observation"])


def test_writes_advantage_and_value_target_matching_reference():
    td = make_batch()
    MonteCarloReturn(gamma=0.9)(td)
    r, d, te = (td["next", k].squeeze(-1).numpy() for k in ("reward", "done", "terminated"))
    expected = np.stack([mc_return_row(*row, 0.9) for row in zip(r, d, te, strict=True)])
    np.testing.assert_allclose(td["value_target"].squeeze(-1).numpy(), expected, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(td["advantage"], td["value_target"])


def test_batch_dims_layout_b1_b2_t():
    td = make_batch((2, 3, 15))
    flat = td.clone().reshape(6, 15)
    MonteCarloReturn(gamma=0.9)(td)
    MonteCarloReturn(gamma=0.9)(flat)
    torch.testing.assert_close(td["advantage"].reshape(6, 15, 1), flat["advantage"])


def test_baselines():
    td = make_batch()
    MonteCarloReturn(gamma=0.9, baseline="batch_mean")(td)
    torch.testing.assert_close(td["advantage"], td["value_target"] - td["value_target"].mean())


def test_running_mean_uses_past_batches_only_and_is_saved():
    est = MonteCarloReturn(gamma=1.0, baseline="running_mean", running_mean_decay=0.5)
    first, second = make_batch(seed=1), make_batch(seed=2)
    est(first)
    m1 = first["value_target"].mean()
    torch.testing.assert_close(first["advantage"], first["value_target"] - m1)  # first batch: its own mean
    est(second)
    torch.testing.assert_close(second["advantage"], second["value_target"] - m1)  # not this batch's mean
    expected = 0.5 * m1 + 0.5 * second["value_target"].mean()
    torch.testing.assert_close(est.running_mean, expected)
    clone = MonteCarloReturn(gamma=1.0, baseline="running_mean", running_mean_decay=0.5)
    clone.load_state_dict(est.state_dict())
    torch.testing.assert_close(clone.running_mean, expected)


def test_value_baseline_equals_torchrl_gae_with_lambda_one():
    """G_t (bootstrapped at truncations and the batch end) - V(s_t) is GAE(lambda=1)."""
    value_net = critic()
    td_ours = make_batch(seed=4)
    td_theirs = td_ours.clone()
    MonteCarloReturn(gamma=0.95, baseline="value", value_network=value_net)(td_ours)
    GAE(gamma=0.95, lmbda=1.0, value_network=value_net)(td_theirs)
    torch.testing.assert_close(td_ours["advantage"], td_theirs["advantage"], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(td_ours["value_target"], td_theirs["value_target"], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(td_ours["state_value"], td_theirs["state_value"])


def test_padding_after_an_unfinished_trajectory_bootstraps_from_the_last_valid_step():
    value_net = ValueOperator(nn.Linear(4, 1), in_keys=["observation"])
    with torch.no_grad():
        value_net.module.weight.zero_()
        value_net.module.bias.fill_(10.0)  # V = 10 everywhere
    td = make_batch((1, 5))
    td["next", "reward"].fill_(1.0)
    td["next", "done"].fill_(False)
    td["next", "terminated"].fill_(False)
    td.set(("collector", "mask"), torch.tensor([[True, True, True, False, False]]))
    MonteCarloReturn(gamma=1.0, baseline="value", value_network=value_net)(td)
    assert td["value_target"].squeeze().tolist() == [13.0, 12.0, 11.0, 0.0, 0.0]


def test_rewards_without_feature_dimension_are_refused():
    td = make_batch((2, 3))
    td["next", "reward"] = td["next", "reward"].squeeze(-1)
    with pytest.raises(ValueError, match="trailing feature dimension"):
        MonteCarloReturn(gamma=0.9)(td)


def test_standardize_and_mask():
    td = make_batch()
    mask = torch.ones(3, 20, dtype=torch.bool)
    mask[:, 15:] = False  # padding: a whole-episode batch
    td["next", "done"][:, 14] = True
    td["next", "reward"][:, 15:] = 1000.0
    td.set(("collector", "mask"), mask)
    MonteCarloReturn(gamma=0.9, standardize=True)(td)
    adv = td["advantage"].squeeze(-1)
    assert (adv[:, 15:] == 0).all()
    torch.testing.assert_close(adv[mask].mean(), torch.tensor(0.0), atol=1e-5, rtol=0)
    torch.testing.assert_close(adv[mask].std(unbiased=False), torch.tensor(1.0), atol=1e-4, rtol=0)


def test_set_keys_like_torchrl():
    td = make_batch()
    td.rename_key_(("next", "reward"), ("next", "r"))
    est = MonteCarloReturn(gamma=0.9)
    est.set_keys(reward="r", advantage="adv", value_target="target")
    est(td)
    assert "adv" in td.keys() and "target" in td.keys() and "advantage" not in td.keys()
    assert ("next", "r") in est.in_keys
    with pytest.raises(KeyError):
        est.set_keys(not_a_key="x")


def test_kwargs_call_like_torchrl():
    td = make_batch()
    est = MonteCarloReturn(gamma=0.9)
    advantage, target = est(
        next_reward=td["next", "reward"], next_done=td["next", "done"], next_terminated=td["next", "terminated"]
    )
    est(td)
    torch.testing.assert_close(advantage, td["advantage"])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"gamma": 1.5}, "gamma"),
        ({"baseline": "median"}, "baseline"),
        ({"baseline": "value"}, "value_network"),
        ({"running_mean_decay": 1.0}, "running_mean_decay"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MonteCarloReturn(**kwargs)

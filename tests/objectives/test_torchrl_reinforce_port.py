"""TorchRL's own ReinforceLoss checks, run against ours.

The checks of ``TestReinforce`` in pytorch/rl's ``test/objectives`` (TorchRL 0.15), with
the same parametrisations (167 cases) and assertions, restated here: code written for
``torchrl.objectives.ReinforceLoss`` must pass them with ``pg_modules.objectives.ReinforceLoss``
in its place. ``PG_PORT_TARGET=torchrl`` runs them against TorchRL's class instead (the
baseline).
"""

from __future__ import annotations

import contextlib
import os
from copy import deepcopy

import pytest
import torch
import torchrl.objectives
from tensordict import TensorDict
from tensordict.nn import (
    NormalParamExtractor,
    ProbabilisticTensorDictModule,
    ProbabilisticTensorDictSequential,
    TensorDictModule,
    TensorDictSequential,
    set_composite_lp_aggregate,
)
from torch import autograd, nn
from torchrl._utils import rl_warnings
from torchrl.data import Unbounded
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives.utils import ValueEstimators
from torchrl.objectives.value import GAE, TD1Estimator, TDLambdaEstimator

import pg_modules.objectives

ReinforceLoss = (torchrl.objectives if os.environ.get("PG_PORT_TARGET") == "torchrl" else pg_modules.objectives).ReinforceLoss
N_OBS, N_ACT, BATCH = 3, 5, 4
#: "gradient not connected": TorchRL's check matches torch < 2.13's wording ("One of the
#: differentiated Tensors ..."); torch 2.13 says "The differentiated Tensor at index 0 ..."
UNUSED = "(One of the|The) differentiated Tensor"
TD_ESTIMATORS = [ValueEstimators.TD1, ValueEstimators.TD0, ValueEstimators.GAE, ValueEstimators.TDLambda]


@pytest.fixture(autouse=True, scope="module")
def _no_composite_aggregation():
    setter = set_composite_lp_aggregate(False)  # TorchRL's loss tests run this way
    setter.set()
    yield
    setter.unset()


def tanh_normal_actor(obs_key="observation"):
    net = nn.Sequential(nn.Linear(N_OBS, 2 * N_ACT), NormalParamExtractor())
    return ProbabilisticActor(
        TensorDictModule(net, in_keys=[obs_key], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        return_log_prob=True,
        spec=Unbounded(N_ACT),
    )


def linear_critic(obs_key="observation", out_keys=None):
    return ValueOperator(nn.Linear(N_OBS, 1), in_keys=[obs_key], out_keys=out_keys)


def shared_trunk_setup(n_obs=3, n_act=4, ncells=4, batch=2, n_hidden=2, T=10):
    """An actor and a critic sharing a common MLP, and a [batch, T] tensordict."""
    common = TensorDictModule(MLP(num_cells=ncells, in_features=n_obs, depth=3, out_features=n_hidden), ["obs"], ["hidden"])
    actor = ProbabilisticTensorDictSequential(
        common,
        TensorDictModule(MLP(num_cells=ncells, in_features=n_hidden, depth=2, out_features=2 * n_act), ["hidden"], ["param"]),
        TensorDictModule(NormalParamExtractor(), ["param"], ["loc", "scale"]),
        ProbabilisticTensorDictModule(in_keys=["loc", "scale"], out_keys=["action"], distribution_class=TanhNormal),
    )
    critic = TensorDictSequential(
        common,
        TensorDictModule(MLP(in_features=n_hidden, num_cells=ncells, depth=2, out_features=1), ["hidden"], ["state_value"]),
    )
    shape = [batch, T]
    flags = {"done": torch.zeros(*shape, 1, dtype=torch.bool), "terminated": torch.zeros(*shape, 1, dtype=torch.bool)}
    td = TensorDict(
        {
            "obs": torch.randn(*shape, n_obs),
            "action": torch.randn(*shape, n_act),
            "action_log_prob": torch.randn(*shape),
            **flags,
            "next": {"obs": torch.randn(*shape, n_obs), "reward": torch.randn(*shape, 1), **flags},
        },
        shape,
        names=[None, "time"],
    )
    return actor, critic, common, td


def no_grad(params) -> bool:
    return all(p.grad is None or (p.grad == 0).all() for p in params)


def test_reset_parameters_recursive():
    loss = ReinforceLoss(tanh_normal_actor(), critic_network=linear_critic())

    def networks_params():
        for name, item in loss.__dict__.items():
            if isinstance(item, nn.Module):
                params = loss._modules.get(f"{name}_params")
                if params is not None:
                    yield f"{name}_params", params._param_td
                else:
                    yield from ((n, p) for n, p in loss.named_parameters() if name in n)
                target = loss._modules.get(f"target_{name}_params")
                if target is not None:
                    yield f"target_{name}_params", target

    shifted = {}
    for name, param in networks_params():
        with torch.no_grad():
            param += 1000
        shifted[name] = param.clone()
    loss.reset_parameters_recursive()
    for name, param in networks_params():
        assert (param != shifted[name]).any(), name


@pytest.mark.parametrize("gradient_mode", [True, False])
@pytest.mark.parametrize("advantage", ["gae", "td", "td_lambda", None])
@pytest.mark.parametrize("td_est", TD_ESTIMATORS + [None])
@pytest.mark.parametrize("delay_value,functional", [[False, True], [False, False], [True, True]])
def test_reinforce_value_net(advantage, gradient_mode, delay_value, td_est, functional):
    value_net = linear_critic()
    actor = tanh_normal_actor()
    estimators = {
        "gae": lambda: GAE(gamma=0.9, lmbda=0.9, value_network=value_net, differentiable=gradient_mode),
        "td": lambda: TD1Estimator(gamma=0.9, value_network=value_net, differentiable=gradient_mode),
        "td_lambda": lambda: TDLambdaEstimator(gamma=0.9, lmbda=0.9, value_network=value_net, differentiable=gradient_mode),
    }
    estimator = estimators[advantage]() if advantage is not None else None
    loss_fn = ReinforceLoss(actor, critic_network=value_net, delay_value=delay_value, functional=functional)
    flags = {"done": torch.zeros(BATCH, 1, dtype=torch.bool), "terminated": torch.zeros(BATCH, 1, dtype=torch.bool)}
    td = TensorDict(
        {
            "observation": torch.randn(BATCH, N_OBS),
            "next": {"observation": torch.randn(BATCH, N_OBS), "reward": torch.randn(BATCH, 1), **flags},
            "action": torch.randn(BATCH, N_ACT),
        },
        [BATCH],
        names=["time"],
    )
    expect_warning = delay_value and rl_warnings()
    with pytest.warns(UserWarning, match="No target network updater has been") if expect_warning else contextlib.nullcontext():
        if estimator is not None:
            target_params = loss_fn.target_critic_network_params if delay_value else None
            estimator(td, params=TensorDict.from_module(value_net), target_params=target_params)
        elif td_est is not None:
            loss_fn.make_value_estimator(td_est)
        out = loss_fn(td)
        autograd.grad(out.get("loss_actor"), actor.parameters(), retain_graph=True)
        autograd.grad(out.get("loss_value"), value_net.parameters(), retain_graph=True)
        with pytest.raises(RuntimeError, match=UNUSED):
            autograd.grad(out.get("loss_actor"), value_net.parameters(), retain_graph=True, allow_unused=False)
        with pytest.raises(RuntimeError, match=UNUSED):
            autograd.grad(out.get("loss_value"), actor.parameters(), retain_graph=True, allow_unused=False)


@pytest.mark.parametrize("td_est", TD_ESTIMATORS)
def test_reinforce_tensordict_keys(td_est):
    actor = tanh_normal_actor()
    loss_fn = ReinforceLoss(actor, critic_network=linear_critic())
    defaults = {
        "advantage": "advantage",
        "value_target": "value_target",
        "value": "state_value",
        "sample_log_prob": "action_log_prob",
        "reward": "reward",
        "done": "done",
        "terminated": "terminated",
    }
    with pytest.raises(ValueError):
        deepcopy(loss_fn).set_keys(unknown_key="test2")
    copy = deepcopy(loss_fn)
    assert {key: getattr(copy.tensor_keys, key) for key in defaults} == defaults
    copy = deepcopy(loss_fn)
    for key in defaults:
        copy.set_keys(**{key: "test1"})
        assert getattr(copy.tensor_keys, key) == "test1"
    copy = deepcopy(loss_fn)
    copy.set_keys(**dict.fromkeys(defaults, "test1"))
    assert all(getattr(copy.tensor_keys, key) == "test1" for key in defaults)

    loss_fn = ReinforceLoss(actor, critic_network=linear_critic(out_keys=["state_value_test"]))
    renamed = {
        "advantage": "advantage_test",
        "value_target": "value_target_test",
        "value": "state_value_test",
        "reward": "reward_test",
        "done": ("done", "test"),
        "terminated": ("terminated", "test"),
    }
    copy = deepcopy(loss_fn)
    copy.set_keys(**renamed)
    copy.make_value_estimator(td_est)
    for key, new in renamed.items():
        assert getattr(copy.value_estimator.tensor_keys, key) == new


@pytest.mark.parametrize("separate_losses", [False, True])
def test_reinforce_tensordict_separate_losses(separate_losses):
    torch.manual_seed(0)
    actor, critic, common, td = shared_trunk_setup()
    loss_fn = ReinforceLoss(actor_network=actor, critic_network=critic, separate_losses=separate_losses)
    out = loss_fn(td)
    assert no_grad(loss_fn.critic_network_params.values(True, True))
    assert no_grad(loss_fn.actor_network_params.values(True, True))
    n_common = len(list(common.parameters()))
    for key in out.keys():
        if not key.startswith("loss") or key == "loss_actor":
            continue
        if key != "loss_value":
            raise NotImplementedError(key)
        out[key].sum().backward(retain_graph=True)
        critic_params = list(loss_fn.critic_network_params.values(True, True))
        actor_params = list(loss_fn.actor_network_params.values(True, True))
        if separate_losses:
            assert no_grad(actor_params)
            assert no_grad(critic_params[:n_common])
            assert not any(p.grad is None or (p.grad == 0).all() for p in critic_params[n_common:])
        else:
            assert not any(p.grad is None or (p.grad == 0).all() for p in critic_params[:n_common])
            assert no_grad(actor_params[n_common:])
            assert not any(p.grad is None or (p.grad == 0).all() for p in critic_params)
        loss_fn.zero_grad()


@pytest.mark.parametrize("action_key", ["action", "action2"])
@pytest.mark.parametrize("observation_key", ["observation", "observation2"])
@pytest.mark.parametrize("reward_key", ["reward", "reward2"])
@pytest.mark.parametrize("done_key", ["done", "done2"])
@pytest.mark.parametrize("terminated_key", ["terminated", "terminated2"])
def test_reinforce_notensordict(action_key, observation_key, reward_key, done_key, terminated_key):
    torch.manual_seed(0)
    loss = ReinforceLoss(actor_network=tanh_normal_actor(observation_key), critic_network=linear_critic(observation_key))
    loss.set_keys(reward=reward_key, done=done_key, action=action_key, terminated=terminated_key)
    kwargs = {
        action_key: torch.randn(BATCH, N_ACT),
        observation_key: torch.randn(BATCH, N_OBS),
        f"next_{reward_key}": torch.randn(BATCH, 1),
        f"next_{done_key}": torch.zeros(BATCH, 1, dtype=torch.bool),
        f"next_{terminated_key}": torch.zeros(BATCH, 1, dtype=torch.bool),
        f"next_{observation_key}": torch.randn(BATCH, N_OBS),
    }
    td = TensorDict(kwargs, [BATCH]).unflatten_keys("_")
    loss_val = loss(**kwargs)
    loss_val_td = loss(td)
    torch.testing.assert_close(loss_val_td.get("loss_actor"), loss_val[0])
    torch.testing.assert_close(loss_val_td.get("loss_value"), loss_val[1])
    loss.select_out_keys("loss_actor")
    assert loss(**kwargs) == loss_val_td["loss_actor"]


@pytest.mark.parametrize("reduction", [None, "none", "mean", "sum"])
def test_reinforce_reduction(reduction):
    torch.manual_seed(0)
    actor, critic, _, td = shared_trunk_setup()
    out = ReinforceLoss(actor_network=actor, critic_network=critic, reduction=reduction)(td)
    for key in (key for key in out.keys() if key.startswith("loss_")):
        assert out[key].shape == (td.shape if reduction == "none" else torch.Size([]))


@pytest.mark.parametrize("clip_value", [True, None, 0.5, torch.tensor(0.5)])
def test_reinforce_value_clipping(clip_value):
    torch.manual_seed(0)
    actor, critic, _, td = shared_trunk_setup()
    advantage = GAE(gamma=0.9, lmbda=0.9, value_network=critic)
    if isinstance(clip_value, bool):
        with pytest.raises(ValueError, match=f"clip_value must be a float or a scalar tensor, got {clip_value}."):
            ReinforceLoss(actor_network=actor, critic_network=critic, clip_value=clip_value)
        return
    loss_fn = ReinforceLoss(actor_network=actor, critic_network=critic, clip_value=clip_value)
    advantage(td)
    value = td.pop(loss_fn.tensor_keys.value)
    if clip_value:
        message = (
            f"clip_value is set to {loss_fn.clip_value}, but the key state_value was not found in the input "
            "tensordict. Make sure that the value_key passed to Reinforce exists in the input tensordict."
        )
        with pytest.raises(KeyError, match=message):
            loss_fn(td)
    td.set(loss_fn.tensor_keys.value, value)
    assert "loss_value" in loss_fn(td).keys()

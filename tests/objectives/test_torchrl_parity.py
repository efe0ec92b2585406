"""Our losses against TorchRL's classes of the same name: same networks, same data, same numbers.

Each case builds both losses on the *same* actor and critic (their parameters are shared,
so gradients land on the same tensors), runs both on copies of one batch with the same
seed (sampled entropies draw the same numbers), and compares every output entry, every
``loss_*`` term's gradient on every network parameter, ``out_keys``, and what each left
in its input.
"""

from __future__ import annotations

import inspect
import warnings

import pytest
import torch
import torchrl.objectives as torchrl_objectives
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import ActorValueOperator, PercentileValueNorm
from torchrl.objectives.utils import ValueEstimators
from torchrl.objectives.value import GAE as TorchRLGAE

import pg_modules.objectives as ours
from tests.objectives.contract import assert_same
from tests.objectives.models import HIDDEN, OBS, batch_for, continuous_actor, discrete_actor, state_value

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

ACTORS = {"discrete": discrete_actor, "continuous": continuous_actor}
TRUNK = "trunk"  # build the networks on one ActorValueOperator trunk
PRECOMPUTE = "precompute"  # an epoch loop's GAE written into the batch beforehand
MASK = "mask"  # padded steps marked by ("collector", "mask")

COMMON = [
    {},
    {"reduction": "none"},
    {"reduction": "sum", "loss_critic_type": "l2"},
    {"loss_critic_type": "l1", "clip_value": 0.2},
    {"functional": False},
    {TRUNK: True, "separate_losses": True},
    {TRUNK: True, "separate_losses": False},
    {PRECOMPUTE: True, "clip_value": 0.1},
    {MASK: True, PRECOMPUTE: True},  # TorchRL's GAE runs across padding, ours does not: same advantage here
]
NORM = {"advantage_norm": PercentileValueNorm}  # a factory: each loss gets its own
PPO_EXTRA = [
    {"normalize_advantage": True},
    {"normalize_advantage": True, "normalize_advantage_exclude_dims": (0,)},
    {"delay_actor": True},
    {"max_importance_ratio": 1.2},
    {"delay_actor": True, "max_importance_ratio": 1.5},
    {"log_explained_variance": False, "entropy_bonus": False},
    {"critic_coeff": 0.5, "entropy_coeff": 0.1},
    NORM,
]
CASES = {
    "ReinforceLoss": COMMON + [{"delay_value": True}, {"delay_value": True, PRECOMPUTE: True}],
    "A2CLoss": COMMON + [{"entropy_coeff": 0.0}, {"critic_coeff": None}, {"critic_coeff": 0.5, "entropy_coeff": 0.1}, NORM],
    "PPOLoss": COMMON + PPO_EXTRA,
    "ClipPPOLoss": COMMON
    + PPO_EXTRA
    + [
        {"clip_epsilon": (0.1, 0.3)},
        {"clip_epsilon": 0.05, "clip_value": True},
        {"clip_epsilon": (0.05, 0.1), "delay_actor": True},
    ],
}
PARAMS = [(name, kind, case) for name, cases in CASES.items() for kind in ACTORS for case in cases]


def _networks(kind, trunk):
    torch.manual_seed(0)
    if not trunk:
        return ACTORS[kind](), state_value()
    common = TensorDictModule(nn.Sequential(nn.Linear(OBS, HIDDEN), nn.Tanh()), ["observation"], ["hidden"])
    operator = ActorValueOperator(common, ACTORS[kind]("hidden", HIDDEN), state_value("hidden", HIDDEN))
    return operator.get_policy_operator(), operator.get_value_operator()


def _batch(actor, critic, case):
    batch = batch_for(actor)
    if case.get(MASK):
        mask = torch.ones(batch.shape, dtype=torch.bool)
        mask[:, 9:] = False
        batch.set(("collector", "mask"), mask)
    if case.get(PRECOMPUTE):
        TorchRLGAE(gamma=0.9, lmbda=0.8, value_network=critic)(batch)
    return batch


def _build(module, name, actor, critic, case):
    kwargs = {k: (v() if isinstance(v, type) else v) for k, v in case.items() if k not in (TRUNK, PRECOMPUTE, MASK)}
    return getattr(module, name)(actor, critic, **kwargs)


def _run(loss, batch):
    torch.manual_seed(3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return loss(batch)


def _grads(out, params):
    """d(term)/d(params) for every loss_* term, ``None`` as zeros."""
    grads = {}
    for key, value in out.items():
        if key.startswith("loss_"):
            gs = torch.autograd.grad(value.sum(), params, allow_unused=True, retain_graph=True)
            grads[key] = [torch.zeros_like(p) if g is None else g for g, p in zip(gs, params, strict=True)]
    return grads


def _compare(name, kind, case, value_type=None):
    actor, critic = _networks(kind, case.get(TRUNK, False))
    theirs = _build(torchrl_objectives, name, actor, critic, case)
    mine = _build(ours, name, actor, critic, case)
    if value_type is not None:
        theirs.make_value_estimator(value_type)
        mine.make_value_estimator(value_type)
    batch = _batch(actor, critic, case)
    their_input, my_input = batch.clone(), batch.clone()
    their_out, my_out = _run(theirs, their_input), _run(mine, my_input)
    assert_same(my_out, their_out)
    # the input: the same estimates left there (ReinforceLoss) or nothing; TorchRL's
    # ReinforceLoss also leaves the actor's intermediate outputs (loc, scale, hidden ...)
    leaked = set(their_input.keys(True, True)) - set(my_input.keys(True, True))
    assert leaked <= {key for module in actor.modules() for key in getattr(module, "out_keys", [])}
    assert_same(my_input, their_input.exclude(*leaked))
    params = list(dict.fromkeys([*actor.parameters(), *critic.parameters()]))
    my_grads, their_grads = _grads(my_out, params), _grads(their_out, params)
    for key, grads in their_grads.items():
        for mine_g, their_g in zip(my_grads[key], grads, strict=True):
            torch.testing.assert_close(mine_g, their_g, msg=key)
    # out_keys: TorchRL's, less the ones its own output lacks (PPO lists loss_critic without a critic loss)
    assert mine.out_keys == [key for key in theirs.out_keys if key in their_out.keys()]
    assert set(theirs.in_keys) <= set(mine.in_keys)
    return my_out


@pytest.mark.parametrize("name, kind, case", PARAMS, ids=[f"{n}-{k}-{i}" for n, k, c in PARAMS for i in [CASES[n].index(c)]])
def test_same_outputs_and_gradients_as_torchrl(name, kind, case):
    _compare(name, kind, case)


ESTIMATORS = [(name, kind, vt) for name in CASES for kind in ACTORS for vt in ValueEstimators]


@pytest.mark.parametrize("name, kind, value_type", ESTIMATORS, ids=[f"{n}-{k}-{v.name}" for n, k, v in ESTIMATORS])
def test_every_value_estimator_gives_torchrls_numbers(name, kind, value_type):
    _compare(name, kind, {}, value_type)


@pytest.mark.parametrize("name", list(CASES))
def test_same_estimator_hyperparameters_by_default(name):
    actor, critic = _networks("discrete", False)
    theirs, mine = getattr(torchrl_objectives, name)(actor, critic), getattr(ours, name)(actor, critic)
    for member in (None, *ValueEstimators):
        theirs.make_value_estimator(member)
        mine.make_value_estimator(member)
        assert mine.value_type == theirs.value_type
        assert isinstance(mine.value_estimator, type(theirs.value_estimator))  # ours subclass TorchRL's
        if member in ours.base.OUR_ESTIMATORS:
            assert type(mine.value_estimator).__module__.startswith("pg_modules.advantages")
        for attr in ("gamma", "lmbda", "differentiable", "average_gae"):
            if hasattr(theirs.value_estimator, attr):
                assert getattr(mine.value_estimator, attr) == getattr(theirs.value_estimator, attr), (member, attr)
        assert mine.value_estimator.tensor_keys == theirs.value_estimator.tensor_keys or set(
            vars(theirs.value_estimator.tensor_keys).items()
        ) <= set(vars(mine.value_estimator.tensor_keys).items())


@pytest.mark.parametrize("name", list(CASES))
def test_same_tensor_keys_and_defaults(name):
    actor, critic = _networks("discrete", False)
    theirs, mine = getattr(torchrl_objectives, name)(actor, critic), getattr(ours, name)(actor, critic)
    assert vars(mine.tensor_keys) == vars(theirs.tensor_keys)
    their_sig = inspect.signature(getattr(torchrl_objectives, name).__init__).parameters
    my_sig = inspect.signature(getattr(ours, name).__init__).parameters
    for arg, param in their_sig.items():
        assert arg in my_sig, arg
        assert (my_sig[arg].default, my_sig[arg].kind) == (param.default, param.kind), arg
    assert type(mine).default_value_estimator == type(theirs).default_value_estimator
    for attr in ("reduction", "loss_critic_type", "entropy_bonus", "samples_mc_entropy", "functional"):
        if hasattr(theirs, attr):
            assert getattr(mine, attr) == getattr(theirs, attr), attr
    for buffer in ("entropy_coeff", "critic_coeff", "clip_epsilon", "clip_value"):
        if hasattr(theirs, buffer):
            assert getattr(mine, buffer) == getattr(theirs, buffer) or getattr(theirs, buffer) is None, buffer


def test_ppo_clip_statistics_react_to_clipping():
    """The clip stats are TorchRL's: compare them where the ratios are far from 1."""
    actor, critic = _networks("discrete", False)
    batch = batch_for(actor)
    batch.set("action_log_prob", batch["action_log_prob"] + torch.randn(batch.shape))
    outs = [_run(module.ClipPPOLoss(actor, critic, clip_epsilon=0.1), batch.clone()) for module in (torchrl_objectives, ours)]
    assert_same(*outs)
    assert 0.2 < float(outs[1]["clip_fraction"]) < 1.0 and float(outs[1]["max_ratio"]) > 1.1


@pytest.mark.parametrize("name", ["A2CLoss", "PPOLoss", "ClipPPOLoss"])
@pytest.mark.parametrize("shift", ["+10", "spread"])
def test_value_clipping_clips_around_the_collectors_value(name, shift):
    """The old ``state_value`` (the collector's) differs from the critic's new one: ``clip_value``
    must clip around the old, which the critic's own run must not overwrite first. With the old
    value shifted by +10 and ``clip_value=0.5`` every value is clipped (TorchRL's loss_critic
    75.0, clip fraction 1.0, on this batch); shifted by N(0, 0.8) some are."""
    actor, critic = _networks("discrete", False)
    batch = batch_for(actor)
    TorchRLGAE(gamma=0.9, lmbda=0.8, value_network=critic)(batch)
    old = batch.get("state_value")
    offset = 10.0 if shift == "+10" else 0.8 * torch.randn(old.shape, generator=torch.Generator().manual_seed(5))
    batch.set("state_value", old + offset)
    outputs = {}
    for module in (torchrl_objectives, ours):
        loss = getattr(module, name)(actor, critic, clip_value=0.5, loss_critic_type="l2")
        data = batch.clone()
        outputs[module] = _run(loss, data)
        if module is ours:  # the input keeps the collector's value
            torch.testing.assert_close(data.get("state_value"), batch.get("state_value"))
    mine, theirs = outputs[ours], outputs[torchrl_objectives]
    torch.testing.assert_close(mine["loss_critic"], theirs["loss_critic"])
    torch.testing.assert_close(mine["value_clip_fraction"], theirs["value_clip_fraction"])
    if shift == "+10":
        assert mine["value_clip_fraction"].item() == 1.0
    else:
        assert 0.0 < mine["value_clip_fraction"].item() < 1.0
    with torch.no_grad():  # and the clipping changes the loss: the unclipped one is another number
        unclipped = _run(getattr(ours, name)(actor, critic, loss_critic_type="l2"), batch.clone())["loss_critic"]
    assert not torch.allclose(unclipped, mine["loss_critic"])


@pytest.mark.parametrize("name", ["A2CLoss", "PPOLoss", "ClipPPOLoss"])
def test_a_missing_old_value_raises_as_torchrls(name):
    actor, critic = _networks("discrete", False)
    batch = batch_for(actor)
    TorchRLGAE(gamma=0.9, lmbda=0.8, value_network=critic)(batch)
    batch = batch.exclude("state_value")
    for module in (torchrl_objectives, ours):
        with pytest.raises(KeyError, match="clip_value is set to 0.5, but the key state_value was not found"):
            _run(getattr(module, name)(actor, critic, clip_value=0.5), batch.clone())


@pytest.mark.parametrize("name", ["ReinforceLoss", "A2CLoss", "PPOLoss", "ClipPPOLoss"])
def test_state_dict_keys_are_torchrls_and_load_strictly_both_ways(name):
    actor, critic = _networks("discrete", False)
    theirs, mine = getattr(torchrl_objectives, name)(actor, critic), getattr(ours, name)(actor, critic)
    assert list(mine.state_dict()) == list(theirs.state_dict())
    mine.load_state_dict(theirs.state_dict())  # strict
    theirs.load_state_dict(mine.state_dict())

"""TD0 / TD1 / TDLambda / GAE / NStep estimators against TorchRL's classes and numpy references."""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.modules import ProbabilisticActor, TanhNormal
from torchrl.objectives import A2CLoss
from torchrl.objectives.utils import ValueEstimators, get_value_estimator_entry
from torchrl.objectives.value import GAE as TorchRLGAE
from torchrl.objectives.value import TD0Estimator, TD1Estimator, TDLambdaEstimator

from pg_modules.advantages import GAE, TD0, TD1, NStep, TDLambda
from tests.advantages.data import OBS_DIM, critic, rollout, with_values
from tests.advantages.reference import mc_return_row, nstep_return_row

PAIRS = {
    "td0": (TD0, TD0Estimator, {"gamma": 0.9}),
    "td1": (TD1, TD1Estimator, {"gamma": 0.9}),
    "tdlambda": (TDLambda, TDLambdaEstimator, {"gamma": 0.9, "lmbda": 0.8}),
    "gae": (GAE, TorchRLGAE, {"gamma": 0.9, "lmbda": 0.8}),
}
SHAPES = [(3, 40), (2, 3, 30)]
OUTPUTS = ["advantage", "value_target", "state_value", ("next", "state_value")]


def run_both(name, td, value_net=None, call=None, **extra):
    ours_cls, theirs_cls, kwargs = PAIRS[name]
    value_net = critic() if value_net is None else value_net
    ours = ours_cls(value_network=value_net, **kwargs, **extra)
    theirs = theirs_cls(value_network=value_net, **kwargs, **extra)
    td_ours, td_theirs = td.clone(), td.clone()
    call = call or (lambda est, data: est(data))
    return call(ours, td_ours), call(theirs, td_theirs)


def assert_same(a, b, keys=OUTPUTS, atol=1e-5):
    for key in keys:
        torch.testing.assert_close(a.get(key), b.get(key), rtol=1e-4, atol=atol, msg=lambda m, key=key: f"{key}: {m}")


def numpy_rows(td, *keys):
    return [td.get(k).squeeze(-1).reshape(-1, td.shape[-1]).detach().numpy() for k in keys]


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("name", PAIRS)
def test_equals_torchrl_estimator(name, shape):
    assert_same(*run_both(name, rollout(shape, seed=1)))


@pytest.mark.parametrize(
    "name, extra", [("gae", {"average_gae": True}), ("tdlambda", {"average_rewards": True}), ("td0", {"average_rewards": True})]
)
def test_equals_torchrl_with_standardization(name, extra):
    assert_same(*run_both(name, rollout(seed=2), **extra))


@pytest.mark.parametrize("name", ["gae", "tdlambda", "td1"])
def test_equals_torchrl_on_the_shifted_single_call_path(name):
    ours, theirs = run_both(name, rollout(seed=3), shifted=True, shifted_budget=8)
    assert_same(ours, theirs, ["advantage", "value_target", "state_value", "shifted_valid"])


@pytest.mark.parametrize("name", PAIRS)
def test_equals_torchrl_with_functional_and_target_params(name):
    value_net = critic()
    params = TensorDict.from_module(value_net)
    target_params = params.clone().apply(lambda p: p + 0.1 * torch.randn_like(p))
    call = lambda est, data: est(data, params=params, target_params=target_params)  # noqa: E731
    assert_same(*run_both(name, rollout(seed=4), value_net, call))


@pytest.mark.parametrize("name", PAIRS)
def test_value_estimate_equals_torchrl(name):
    ours_est, theirs = run_both(name, rollout(seed=5), call=lambda est, data: est.value_estimate(data))
    torch.testing.assert_close(ours_est, theirs, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("name", PAIRS)
def test_without_value_network_reads_the_values(name):
    td = with_values(rollout(seed=6), critic())
    ours_cls, theirs_cls, kwargs = PAIRS[name]
    ours = ours_cls(value_network=None, **kwargs)(td.clone())
    theirs = theirs_cls(value_network=None, **kwargs)(td.clone())
    assert_same(ours, theirs, ["advantage", "value_target"])


@pytest.mark.parametrize("name", PAIRS)
def test_critic_target_mc_is_the_bootstrapped_discounted_return(name):
    td = rollout((2, 3, 30), seed=7)
    ours_cls, _, kwargs = PAIRS[name]
    value_net = critic()
    mc = ours_cls(value_network=value_net, critic_target="mc", **kwargs)(td.clone())
    default = ours_cls(value_network=value_net, **kwargs)(td.clone())
    torch.testing.assert_close(mc["advantage"], default["advantage"])  # the advantage is the estimator's
    reward, done, terminated, next_value = numpy_rows(
        mc, ("next", "reward"), ("next", "done"), ("next", "terminated"), ("next", "state_value")
    )
    expected = np.stack(
        [mc_return_row(*row[:3], 0.9, next_value=row[3]) for row in zip(reward, done, terminated, next_value, strict=True)]
    )
    got = mc["value_target"].squeeze(-1).reshape(expected.shape).numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(
        ours_cls(value_network=value_net, critic_target="mc", **kwargs).value_estimate(td.clone()), mc["value_target"]
    )


@pytest.mark.parametrize("name", PAIRS)
def test_critic_target_td_is_torchrls_value_target(name):
    td = rollout(seed=8)
    ours_cls, theirs_cls, kwargs = PAIRS[name]
    value_net = critic()
    explicit = ours_cls(value_network=value_net, critic_target="td", **kwargs)(td.clone())
    theirs = theirs_cls(value_network=value_net, **kwargs)(td.clone())
    torch.testing.assert_close(explicit["value_target"], theirs["value_target"], rtol=1e-4, atol=1e-5)


def test_bad_critic_target():
    with pytest.raises(ValueError, match="critic_target"):
        GAE(gamma=0.9, lmbda=0.9, value_network=None, critic_target="monte-carlo")
    with pytest.raises(ValueError, match="critic_target"):
        NStep(gamma=0.9, n=3, value_network=None, critic_target="TD")


# ----------------------------------------------------------------------------- collector mask


def padded(seed=9):
    """Rows of 30 steps whose first 30, 21 and 12 are valid; padding holds garbage."""
    td = rollout((3, 30), seed=seed)
    lengths = [30, 21, 12]
    mask = torch.arange(30).expand(3, 30) < torch.tensor(lengths).unsqueeze(-1)
    td["next", "reward"][~mask] = 1000.0
    td.set(("collector", "mask"), mask)
    return td, lengths


def test_gae_collector_mask_is_torchrls_valid_key():
    td, _ = padded()
    value_net = critic()
    ours = GAE(gamma=0.9, lmbda=0.8, value_network=value_net, average_gae=True)(td.clone())
    theirs_est = TorchRLGAE(gamma=0.9, lmbda=0.8, value_network=value_net, average_gae=True)
    theirs_est.set_keys(valid=("collector", "mask"))
    assert_same(ours, theirs_est(td.clone()), ["advantage", "value_target"])


def test_gae_valid_key_and_collector_mask_combine():
    td, _ = padded()
    valid = torch.ones(3, 30, dtype=torch.bool)
    valid[:, 25:] = False
    td["valid"] = valid
    value_net = critic()
    ours = GAE(gamma=0.9, lmbda=0.8, value_network=value_net)
    ours.set_keys(valid="valid")
    theirs = TorchRLGAE(gamma=0.9, lmbda=0.8, value_network=value_net)
    theirs.set_keys(valid="both")
    expected = theirs(td.clone().set("both", valid & td["collector", "mask"]))
    assert_same(ours(td.clone()), expected, ["advantage", "value_target"])


@pytest.mark.parametrize("name", PAIRS)
@pytest.mark.parametrize("critic_target", ["td", "mc"])
def test_padding_is_cut_off_like_a_shorter_batch(name, critic_target):
    td, lengths = padded()
    ours_cls, _, kwargs = PAIRS[name]
    value_net = critic()
    out = ours_cls(value_network=value_net, critic_target=critic_target, **kwargs)(td.clone())
    for row, length in enumerate(lengths):
        alone = td[row : row + 1, :length].clone().exclude("collector")
        expected = ours_cls(value_network=value_net, critic_target=critic_target, **kwargs)(alone)
        for key in ("advantage", "value_target"):
            got = out[key][row : row + 1]
            torch.testing.assert_close(got[:, :length], expected[key], rtol=1e-5, atol=1e-5)
            assert (got[:, length:] == 0).all()


def test_nstep_collector_mask():
    td, lengths = padded()
    value_net = critic()
    out = NStep(gamma=0.9, n=4, value_network=value_net)(td.clone())
    alone = td[1:2, : lengths[1]].clone().exclude("collector")
    torch.testing.assert_close(
        out["value_target"][1:2, : lengths[1]], NStep(gamma=0.9, n=4, value_network=value_net)(alone)["value_target"]
    )
    assert (out["advantage"][1, lengths[1] :] == 0).all()


# ----------------------------------------------------------------------------- NStep


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("n", [1, 3, 10])
def test_nstep_matches_numpy_reference(shape, n):
    td = rollout(shape, seed=10)
    out = NStep(gamma=0.9, n=n, value_network=critic())(td)
    reward, done, terminated, next_value, value = numpy_rows(
        out, ("next", "reward"), ("next", "done"), ("next", "terminated"), ("next", "state_value"), "state_value"
    )
    expected = np.stack([nstep_return_row(*row, 0.9, n) for row in zip(reward, done, terminated, next_value, strict=True)])
    np.testing.assert_allclose(out["value_target"].squeeze(-1).reshape(expected.shape).numpy(), expected, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(
        out["advantage"].squeeze(-1).reshape(expected.shape).numpy(), expected - value, rtol=1e-4, atol=1e-4
    )


def test_nstep_one_is_td0_and_long_is_td1():
    td = rollout(seed=11)
    value_net = critic()
    assert_same(
        NStep(gamma=0.9, n=1, value_network=value_net)(td.clone()), TD0Estimator(gamma=0.9, value_network=value_net)(td.clone())
    )
    assert_same(
        NStep(gamma=0.9, n=40, value_network=value_net)(td.clone()), TD1Estimator(gamma=0.9, value_network=value_net)(td.clone())
    )


def test_nstep_arguments():
    with pytest.raises(ValueError, match="n must be a positive integer"):
        NStep(gamma=0.9, n=0, value_network=None)
    est = NStep(gamma=0.9, n=2, value_network=critic(), deactivate_vmap=True, time_dim=-1)
    assert est.n == 2 and est.deactivate_vmap and float(est.gamma) == pytest.approx(0.9)
    est(rollout(seed=12))


# ----------------------------------------------------------------------------- TorchRL integration


def a2c_setup(seed=0):
    torch.manual_seed(seed)
    actor = ProbabilisticActor(
        TensorDictModule(
            nn.Sequential(nn.Linear(OBS_DIM, 4), NormalParamExtractor()), in_keys=["observation"], out_keys=["loc", "scale"]
        ),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
    )
    td = rollout((4, 25), seed=seed)
    td["action"] = torch.rand(4, 25, 2) * 1.8 - 0.9
    return actor, critic(seed), td


def test_our_gae_plugs_into_torchrl_a2c_loss_and_gives_torchrls_loss():
    actor, value_net, td = a2c_setup()
    theirs = A2CLoss(actor, value_net)  # its default estimator: TorchRL's GAE(0.99, 0.95), differentiable
    ours = A2CLoss(actor, value_net)
    ours.make_value_estimator(GAE(gamma=0.99, lmbda=0.95, value_network=value_net, differentiable=True))
    assert type(ours.value_estimator) is GAE and type(theirs.value_estimator) is TorchRLGAE
    loss_ours, loss_theirs = ours(td.clone()), theirs(td.clone())
    for key in ("loss_objective", "loss_critic"):
        torch.testing.assert_close(loss_ours[key], loss_theirs[key], rtol=1e-4, atol=1e-5)
    grads = []
    for loss in (loss_ours, loss_theirs):
        actor.zero_grad(), value_net.zero_grad()
        (loss["loss_objective"] + loss["loss_critic"]).backward()
        grads.append([p.grad.clone() for p in [*actor.parameters(), *value_net.parameters()]])
    for mine, their in zip(*grads, strict=True):
        torch.testing.assert_close(mine, their, rtol=1e-4, atol=1e-5)


def test_a2c_make_value_estimator_with_our_class_and_torchrls_dispatch_unaffected():
    actor, value_net, td = a2c_setup(1)
    loss = A2CLoss(actor, value_net)
    loss.make_value_estimator(TDLambda, gamma=0.9, lmbda=0.9, value_network=value_net)
    assert type(loss.value_estimator) is TDLambda
    loss(td.clone())
    loss.make_value_estimator(NStep(gamma=0.9, n=5, value_network=value_net))
    loss(td.clone())
    for value_type, cls in [
        (ValueEstimators.GAE, TorchRLGAE),
        (ValueEstimators.TD0, TD0Estimator),
        (ValueEstimators.TD1, TD1Estimator),
        (ValueEstimators.TDLambda, TDLambdaEstimator),
    ]:
        assert get_value_estimator_entry(value_type).cls is cls
        loss.make_value_estimator(value_type)
        assert type(loss.value_estimator) is cls


def test_keys_like_torchrl():
    value_net = critic()
    for name, (ours_cls, theirs_cls, kwargs) in PAIRS.items():
        ours, theirs = ours_cls(value_network=value_net, **kwargs), theirs_cls(value_network=value_net, **kwargs)
        assert ours.in_keys == theirs.in_keys and ours.out_keys == theirs.out_keys, name
        assert ours.tensor_keys.mask == ("collector", "mask")
    td = rollout(seed=13)
    td.rename_key_(("next", "reward"), ("next", "r"))
    est = GAE(gamma=0.9, lmbda=0.9, value_network=value_net)
    est.set_keys(reward="r", advantage="adv", value_target="target", mask=("collector", "valid"))
    est(td)
    assert {"adv", "target"} <= set(td.keys()) and "advantage" not in td.keys()
    assert ("next", "r") in est.in_keys
    with pytest.raises(KeyError):
        est.set_keys(not_a_key="x")
    with pytest.raises(RuntimeError, match="deprecated"):
        TD0(gamma=0.9, value_network=value_net, advantage_key="adv")  # TorchRL's constructor rule


def test_unpacked_kwargs_call_like_torchrl():
    td = rollout(seed=14)
    value_net = critic()
    inputs = dict(
        observation=td["observation"],
        next_observation=td["next", "observation"],
        next_reward=td["next", "reward"],
        next_done=td["next", "done"],
        next_terminated=td["next", "terminated"],
    )
    for ours_cls, theirs_cls, kwargs in PAIRS.values():
        mine = ours_cls(value_network=value_net, **kwargs)(**inputs)
        theirs = theirs_cls(value_network=value_net, **kwargs)(**inputs)
        for a, b in zip(mine, theirs, strict=True):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("name", PAIRS)
def test_no_grad_unless_differentiable(name):
    ours_cls, theirs_cls, kwargs = PAIRS[name]
    td = with_values(rollout(seed=15), critic())
    value = td["state_value"].clone().requires_grad_()
    next_value = td["next", "state_value"].clone().requires_grad_()
    td["state_value"], td["next", "state_value"] = value, next_value
    assert not ours_cls(value_network=None, **kwargs)(td.clone())["advantage"].requires_grad
    weights = torch.randn_like(value)
    grads = []
    for cls in (ours_cls, theirs_cls):
        advantage = cls(value_network=None, differentiable=True, **kwargs)(td.clone())["advantage"]
        grads.append(torch.autograd.grad((advantage * weights).sum(), value))
    torch.testing.assert_close(grads[0], grads[1], rtol=1e-4, atol=1e-5)


def image_rollout(shape, seed=None):
    """A rollout of 32x32 frames, ``(data, done)``: ``next`` states are the next step's states but
    at episode ends (another frame: the final one, not the reset one) and at the batch's last step."""
    generator = torch.Generator().manual_seed(len(shape) if seed is None else seed)
    *batch, T = shape
    frames = torch.randint(0, 4, (*batch, T + 1, 1, 32, 32), generator=generator, dtype=torch.uint8)
    done = torch.rand(*batch, T, 1, generator=generator) < 0.15
    state = frames[..., :-1, :, :, :].clone()
    next_state = frames[..., 1:, :, :, :].clone()
    finals = torch.randint(0, 4, next_state.shape, generator=generator, dtype=torch.uint8)
    next_state = torch.where(done.view(*batch, T, 1, 1, 1), finals, next_state)  # final frames differ from the reset ones
    data = TensorDict(
        {
            "observation": state,
            "next": {
                "observation": next_state,
                "reward": torch.randn(*batch, T, 1, generator=generator),
                "done": done,
                "terminated": done & (torch.rand(*batch, T, 1, generator=generator) < 0.5),
            },
        },
        shape,
    )
    return data, done


class CountingCritic(nn.Module):
    """A critic on 32x32 frames that records how many states each call gets."""

    def __init__(self):
        super().__init__()
        torch.manual_seed(0)
        self.net = nn.Sequential(nn.Flatten(-3), nn.Linear(1024, 8), nn.Tanh(), nn.Linear(8, 1))
        self.calls = []

    def forward(self, x):
        self.calls.append(x.float().flatten(0, -4).shape[0])
        return self.net(x.float().flatten(0, -4)).unflatten(0, x.shape[:-3])


@pytest.mark.parametrize("name", list(PAIRS))
def test_skip_existing_keeps_collected_values_and_runs_the_critic_on_episode_ends_only(name):
    """A batch with the collector's ``V(s_t)`` only (rollout values): under ``skip_existing`` the
    critic runs on the ``s'_t`` that are not ``s_{t+1}`` alone, the stored values are kept, and
    the estimates equal TorchRL's on the batch without them (TorchRL's own estimator cannot take
    ``V(s_t)`` without ``V(s'_t)``: it stacks the two tensordicts, whose keys then differ)."""
    from tensordict.nn import set_skip_existing

    data, done = image_rollout((3, 20), seed=5)
    critic_module = CountingCritic()
    value_net = TensorDictModule(critic_module, in_keys=["observation"], out_keys=["state_value"])
    ours_cls, theirs_cls, kwargs = PAIRS[name]
    theirs = theirs_cls(value_network=value_net, **kwargs)(data.clone())
    with torch.no_grad():
        data.set("state_value", critic_module(data["observation"]))
    stored = data["state_value"].clone()
    critic_module.calls.clear()
    with set_skip_existing(True):
        ours = ours_cls(value_network=value_net, **kwargs)(data.clone())
    assert critic_module.calls == [int(done[:, :-1].sum()) + 3], "the next states that are no later state, nothing else"
    assert_same(ours, theirs)
    assert torch.equal(ours["state_value"], stored)
    # the stored values are the ones used: other numbers give other estimates
    data.set("state_value", stored + 1.0)
    with set_skip_existing(True):
        shifted = ours_cls(value_network=value_net, **kwargs)(data.clone())
    assert not torch.allclose(shifted["advantage"], ours["advantage"])


@pytest.mark.parametrize("name", list(PAIRS))
@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("trunk", [False, True])
def test_image_states_reuse_next_values_and_equal_torchrl(name, shape, trunk, monkeypatch):
    """Image observations: the critic runs on s_t and only on the s'_t that are not s_{t+1}
    (episode ends, the batch's last step); values and estimates equal TorchRL's two passes."""
    import pg_modules.advantages.temporal_difference as td_module

    data, done = image_rollout(shape)
    batch = shape[:-1]
    counting = CountingCritic()
    calls = counting.calls
    value_net = TensorDictModule(counting, in_keys=["observation"], out_keys=["state_value"])
    if trunk:  # a shared trunk's value half: the tensordict path
        from tensordict.nn import TensorDictSequential

        value_net = TensorDictSequential(
            TensorDictModule(counting, in_keys=["observation"], out_keys=["hidden"]),
            TensorDictModule(nn.Identity(), in_keys=["hidden"], out_keys=["state_value"]),
        )
    ours, theirs = run_both(name, data, value_net)
    assert_same(ours, theirs)
    ends = int(done[..., :-1, :].sum()) + int(torch.Size(batch).numel())
    assert calls[:2] == [torch.Size(shape).numel(), ends], "ours: every state, then the next states that are no later state"
    # below the feature threshold: one stacked pass over both, the same values
    monkeypatch.setattr(td_module, "REUSE_NEXT_STATE_FEATURES", 10**9)
    calls.clear()
    again, _ = run_both(name, data, value_net)
    assert calls[0] == 2 * torch.Size(shape).numel()
    assert_same(again, theirs)


@pytest.mark.parametrize(
    "dtype, row",
    [(torch.uint8, (4, 8, 8)), (torch.uint8, (3, 5)), (torch.bool, (16,)), (torch.int32, (6,)), (torch.float32, (8,))],
)
@pytest.mark.parametrize("offset", [0, 1])
def test_rows_equal_is_elementwise_equality_of_whole_rows(dtype, row, offset):
    """Rows that differ in one element only, wherever it is, are told apart: on 8-byte words where
    the rows are whole aligned words, elementwise where they are not (15 bytes, an odd offset)."""
    from pg_modules.advantages.temporal_difference import _rows_equal

    size = math.prod(row)
    base = (torch.arange(size) % 2).to(dtype).view(row)
    rows = base.expand(size + 2, *row).clone()
    for i in range(size):  # row i differs from base at element i only
        flat = rows[i].view(-1)
        flat[i] = (1 - flat[i].int()).to(dtype) if dtype == torch.bool else flat[i] + 1
    padded = torch.cat([base.view(1, *row).expand(offset, *row), rows]) if offset else rows
    a = padded.narrow(0, offset, size + 2).view(1, size + 2, *row)  # unaligned when offset=1
    b = base.expand(1, size + 2, *row)
    expected = (a == b).flatten(2).all(-1)
    assert expected[0, :size].logical_not().all() and expected[0, size:].all()
    assert torch.equal(_rows_equal(a, b, 2), expected)


# ------------------------------------------------------------------ recurrent critics, skip_existing
def recurrent_rollout(module: str, seed: int = 0):
    """A GRU/LSTM value network (TorchRL's ``GRUModule``/``LSTMModule``) over ``[B, T]`` steps with
    episode ends every 4 steps: ``is_init`` marks each episode's first step, and the stored hidden
    states (``rs_h``/``rs_c`` and their ``next`` entries) are the ones the collector would carry."""
    from tensordict.nn import TensorDictSequential
    from torchrl.modules import GRUModule, LSTMModule

    torch.manual_seed(seed)
    batch, steps, obs_dim, hidden = 3, 12, 4, 8
    done = torch.zeros(batch, steps, 1, dtype=torch.bool)
    done[:, 3::4] = True
    is_init = torch.zeros_like(done)
    is_init[:, 0] = True
    is_init[:, 1:] = done[:, :-1]
    keys = ["rs_h"] + (["rs_c"] if module == "lstm" else [])
    cls = LSTMModule if module == "lstm" else GRUModule
    recurrent = cls(
        input_size=obs_dim,
        hidden_size=hidden,
        in_keys=["observation", *keys],
        out_keys=["intermediate", *(("next", key) for key in keys)],
        python_based=True,
        recurrent_backend="pad",
    )
    value_net = TensorDictSequential(recurrent, TensorDictModule(nn.Linear(hidden, 1), ["intermediate"], ["state_value"]))
    td = TensorDict(
        {
            "observation": torch.randn(batch, steps, obs_dim),
            "is_init": is_init,
            "next": {
                "observation": torch.randn(batch, steps, obs_dim),
                "reward": torch.randn(batch, steps, 1),
                "done": done,
                "terminated": done.clone(),
                "is_init": done.clone(),
            },
        },
        [batch, steps],
        names=[None, "time"],
    )
    state = {key: torch.zeros(batch, 1, hidden) for key in keys}
    stored = {key: torch.zeros(batch, steps, 1, hidden) for key in keys}
    following = {key: torch.zeros(batch, steps, 1, hidden) for key in keys}
    with torch.no_grad():  # the collector's pass: the hidden state each step started from and ended with
        for t in range(steps):
            for key in keys:
                state[key] = torch.where(is_init[:, t, :, None], torch.zeros_like(state[key]), state[key])
                stored[key][:, t] = state[key]
            step = recurrent(TensorDict({"observation": td["observation"][:, t], "is_init": is_init[:, t], **state}, [batch]))
            for key in keys:
                state[key] = step["next", key]
                following[key][:, t] = state[key]
    for key in keys:
        td[key], td["next", key] = stored[key], following[key]
    return td, value_net


@pytest.mark.parametrize("module", ["gru", "lstm"])
@pytest.mark.parametrize("name", list(PAIRS))
def test_recurrent_critics_restart_at_episode_ends_as_torchrls(name, module):
    """With ``shifted=False`` the next-state pass must begin a new hidden state where an episode
    begins (TorchRL copies the root ``is_init`` into ``("next", "is_init")``); ours carried it
    across episode ends and disagreed by up to 0.55."""
    td, value_net = recurrent_rollout(module)
    ours, theirs = run_both(name, td, value_net=value_net)
    assert_same(ours, theirs)
    # the resets matter on this data: without them the next values are other numbers
    no_resets = td.clone()
    no_resets["is_init"] = torch.zeros_like(td["is_init"])
    no_resets["is_init"][:, 0] = True
    no_resets["next", "is_init"] = torch.zeros_like(td["next", "is_init"])
    carried, _ = run_both(name, no_resets, value_net=value_net)
    assert (carried["next", "state_value"] - ours["next", "state_value"]).abs().max() > 1e-3


@pytest.mark.parametrize("name", list(PAIRS))
@pytest.mark.parametrize("skip", [True, False, None])
def test_skip_existing_keeps_the_stored_values(name, skip):
    """``skip_existing=True`` keeps the ``state_value`` entries already in the batch (the value
    network is not run); ``False``/``None`` (TorchRL's global default) recompute them."""
    td = rollout((2, 10))
    stored = torch.full((2, 10, 1), 7.0)
    td.set("state_value", stored.clone())
    td.set(("next", "state_value"), stored.clone())
    ours, theirs = run_both(name, td, skip_existing=skip)
    for key in ("state_value", ("next", "state_value")):
        assert torch.equal(ours.get(key) == 7.0, theirs.get(key) == 7.0)
    assert bool((ours.get("state_value") == 7.0).all()) is bool(skip)
    torch.testing.assert_close(ours.get("advantage"), theirs.get("advantage"), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("module", ["gru", "lstm"])
def test_nstep_with_a_recurrent_critic_restarts_at_episode_ends_too(module):
    """NStep has no TorchRL twin: its values come from the same pass as TD0's, which restarts
    the hidden state where an episode begins (test above)."""
    td, value_net = recurrent_rollout(module)
    td0 = TD0(gamma=0.9, value_network=value_net)(td.clone())
    nstep = NStep(gamma=0.9, n=3, value_network=value_net)(td.clone())
    torch.testing.assert_close(nstep["next", "state_value"], td0["next", "state_value"])
    torch.testing.assert_close(nstep["state_value"], td0["state_value"])


@pytest.mark.parametrize("differentiable", [True, False])
def test_the_critic_is_held_out_of_the_graph_only_where_there_is_one(differentiable):
    """Called without parameters, a differentiable estimator (it computes with gradients on)
    runs its critic with the parameters held out of the graph (TorchRL's ``hold_out_net``:
    ``requires_grad`` off during the pass, on again after); a non-differentiable one computes
    under ``no_grad``, where there is no graph, and leaves the parameters alone. The values are
    TorchRL's either way."""
    value_net = critic()
    seen = []
    value_net.module.register_forward_hook(
        lambda module, args, output: seen.append({p.requires_grad for p in module.parameters()})
    )
    td = rollout((3, 40))
    out = GAE(gamma=0.9, lmbda=0.8, value_network=value_net, differentiable=differentiable)(td.clone())
    assert seen == [{not differentiable}]
    assert all(p.requires_grad for p in value_net.parameters())
    assert not out["advantage"].requires_grad
    reference = TorchRLGAE(gamma=0.9, lmbda=0.8, value_network=value_net, differentiable=differentiable)(td.clone())
    assert_same(out, reference)

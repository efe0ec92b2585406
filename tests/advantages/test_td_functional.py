"""Our TD functional against TorchRL's (loop and vec_ variants) and plain-numpy references."""

import inspect

import numpy as np
import pytest
import torch
import torchrl.objectives.value.functional as torchrl_functional

from pg_modules.advantages import functional as ours
from tests.advantages.reference import gae_row, mc_return_row, nstep_return_row, random_batch

SHAPES = [(3, 60), (2, 3, 45)]  # [B, T] and [B1, B2, T]; a feature dim of 1 is added


def batch(shape, seed=0, dtype=torch.float32):
    """value, next_value, reward, done, terminated as ``[*shape, 1]`` tensors, plus the numpy arrays."""
    reward, done, terminated, next_value = random_batch(shape, seed=seed)
    value = np.random.default_rng(seed + 100).normal(size=shape)
    arrays = dict(value=value, next_value=next_value, reward=reward, done=done, terminated=terminated)
    tensors = {k: torch.as_tensor(v, dtype=torch.bool if v.dtype == bool else dtype).unsqueeze(-1) for k, v in arrays.items()}
    assert tensors["done"].any() and (tensors["done"] & ~tensors["terminated"]).any()
    assert not tensors["done"][..., -1, :].all()  # some rows end unfinished
    return tensors, arrays


def rows(*arrays):
    """Iterate the [T] rows of [*B, T] arrays together."""
    return zip(*(a.reshape(-1, a.shape[-1]) for a in arrays), strict=True)


def close(a, b, atol=1e-5):
    torch.testing.assert_close(a, b.to(a.dtype), rtol=1e-5, atol=atol)


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("torchrl_fn", ["generalized_advantage_estimate", "vec_generalized_advantage_estimate"])
def test_gae_equals_torchrl(shape, torchrl_fn):
    t, _ = batch(shape)
    args = (0.97, 0.9, t["value"], t["next_value"], t["reward"], t["done"], t["terminated"])
    advantage, target = ours.generalized_advantage_estimate(*args)
    their_advantage, their_target = getattr(torchrl_functional, torchrl_fn)(*args)
    close(advantage, their_advantage)
    close(target, their_target)


@pytest.mark.parametrize("shape", SHAPES)
def test_gae_matches_numpy_definition(shape):
    t, a = batch(shape, seed=1, dtype=torch.float64)
    advantage, _ = ours.generalized_advantage_estimate(
        0.97, 0.9, t["value"], t["next_value"], t["reward"], t["done"], t["terminated"]
    )
    expected = np.stack(
        [
            gae_row(r, d, te, v, nv, 0.97, 0.9)
            for r, d, te, v, nv in rows(a["reward"], a["done"], a["terminated"], a["value"], a["next_value"])
        ]
    )
    np.testing.assert_allclose(advantage.squeeze(-1).reshape(expected.shape).numpy(), expected, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize(
    "ours_fn, torchrl_fns",
    [
        ("td1_return_estimate", ["td1_return_estimate", "vec_td1_return_estimate"]),
        ("td1_advantage_estimate", ["td1_advantage_estimate", "vec_td1_advantage_estimate"]),
    ],
)
def test_td1_equals_torchrl(shape, ours_fn, torchrl_fns):
    t, _ = batch(shape, seed=2)
    value_args = (t["value"],) if "advantage" in ours_fn else ()
    args = (0.95, *value_args, t["next_value"], t["reward"], t["done"], t["terminated"])
    got = getattr(ours, ours_fn)(*args)
    for fn in torchrl_fns:
        close(got, getattr(torchrl_functional, fn)(*args))


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize(
    "ours_fn, torchrl_fns",
    [
        ("td_lambda_return_estimate", ["td_lambda_return_estimate", "vec_td_lambda_return_estimate"]),
        ("td_lambda_advantage_estimate", ["td_lambda_advantage_estimate", "vec_td_lambda_advantage_estimate"]),
    ],
)
def test_td_lambda_equals_torchrl(shape, ours_fn, torchrl_fns):
    t, _ = batch(shape, seed=3)
    value_args = (t["value"],) if "advantage" in ours_fn else ()
    args = (0.95, 0.8, *value_args, t["next_value"], t["reward"], t["done"], t["terminated"])
    got = getattr(ours, ours_fn)(*args)
    for fn in torchrl_fns:
        close(got, getattr(torchrl_functional, fn)(*args))


@pytest.mark.parametrize("shape", SHAPES)
def test_td0_equals_torchrl(shape):
    t, _ = batch(shape, seed=4)
    close(
        ours.td0_return_estimate(0.9, t["next_value"], t["reward"], t["terminated"]),
        torchrl_functional.td0_return_estimate(0.9, t["next_value"], t["reward"], t["terminated"]),
        atol=0,
    )
    args = (0.9, t["value"], t["next_value"], t["reward"], t["done"], t["terminated"])
    close(ours.td0_advantage_estimate(*args), torchrl_functional.td0_advantage_estimate(*args), atol=0)


def test_td1_is_the_bootstrapped_monte_carlo_return():
    t, a = batch((4, 50), seed=5, dtype=torch.float64)
    got = ours.td1_return_estimate(0.9, t["next_value"], t["reward"], t["done"], t["terminated"]).squeeze(-1)
    expected = np.stack(
        [
            mc_return_row(r, d, te, 0.9, next_value=nv)
            for r, d, te, nv in rows(a["reward"], a["done"], a["terminated"], a["next_value"])
        ]
    )
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize(
    "fn, extra",
    [("generalized_advantage_estimate", (0.9,)), ("td_lambda_advantage_estimate", (0.9,)), ("td1_advantage_estimate", ())],
)
def test_per_step_gamma_and_lambda_equal_torchrl(fn, extra):
    t, _ = batch((3, 40), seed=6)
    generator = torch.Generator().manual_seed(0)
    gamma = 0.9 + 0.1 * torch.rand(t["reward"].shape, generator=generator)
    lmbda = tuple(0.7 + 0.3 * torch.rand(t["reward"].shape, generator=generator) for _ in extra)
    args = (gamma, *lmbda, t["value"], t["next_value"], t["reward"], t["done"], t["terminated"])
    got, theirs = getattr(ours, fn)(*args), getattr(torchrl_functional, fn)(*args)
    if isinstance(got, tuple):
        got, theirs = got[0], theirs[0]
    close(got, theirs)
    if fn != "generalized_advantage_estimate":  # TorchRL's per-start discounting
        close(getattr(ours, fn)(*args, False), getattr(torchrl_functional, fn)(*args, False))


def test_scalar_tensor_gamma_and_rolling_gamma_rules():
    t, _ = batch((2, 30), seed=7)
    args = (t["next_value"], t["reward"], t["done"], t["terminated"])
    close(
        ours.td_lambda_return_estimate(torch.tensor(0.9), torch.tensor(0.8), *args),
        ours.td_lambda_return_estimate(0.9, 0.8, *args),
        atol=1e-6,
    )
    with pytest.raises(RuntimeError, match="rolling_gamma=False"):
        ours.td1_return_estimate(0.9, *args, rolling_gamma=False)
    with pytest.raises(RuntimeError, match="rolling_gamma=False"):
        torchrl_functional.td1_return_estimate(0.9, *args, rolling_gamma=False)


@pytest.mark.parametrize("fn", ["generalized_advantage_estimate", "td_lambda_return_estimate", "td1_return_estimate"])
def test_time_dim(fn):
    t, _ = batch((3, 35), seed=8)
    coefs = (0.9, 0.8) if fn != "td1_return_estimate" else (0.9,)
    names = (
        ["value", "next_value", "reward", "done", "terminated"]
        if fn.startswith("generalized")
        else ["next_value", "reward", "done", "terminated"]
    )
    time_first = [t[k].transpose(0, 1) for k in names]  # [T, B, 1], time_dim=0
    got = getattr(ours, fn)(*coefs, *time_first, time_dim=0)
    theirs = getattr(torchrl_functional, fn)(*coefs, *time_first, time_dim=0)
    default = getattr(ours, fn)(*coefs, *(t[k] for k in names))
    if isinstance(got, tuple):
        got, theirs, default = got[0], theirs[0], default[0]
    close(got, theirs)
    close(got.transpose(0, 1), default)


def test_signatures_match_torchrl():
    for name in [
        "generalized_advantage_estimate",
        "td0_advantage_estimate",
        "td0_return_estimate",
        "td1_return_estimate",
        "td1_advantage_estimate",
        "td_lambda_return_estimate",
        "td_lambda_advantage_estimate",
    ]:
        mine = inspect.signature(getattr(ours, name)).parameters
        theirs = inspect.signature(getattr(torchrl_functional, name)).parameters
        assert [(p.name, p.kind, p.default) for p in mine.values()] == [(p.name, p.kind, p.default) for p in theirs.values()], (
            name
        )


def test_shape_mismatch_raises_like_torchrl():
    t, _ = batch((2, 40))
    with pytest.raises(RuntimeError, match="must share a unique shape"):
        ours.generalized_advantage_estimate(0.9, 0.9, t["value"][:, :20], t["next_value"], t["reward"], t["done"])


# ----------------------------------------------------------------------------- n-step


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 17])
def test_nstep_matches_numpy_reference(shape, n):
    t, a = batch(shape, seed=9, dtype=torch.float64)
    got = ours.nstep_return_estimate(0.9, n, t["next_value"], t["reward"], t["done"], t["terminated"]).squeeze(-1)
    expected = np.stack(
        [
            nstep_return_row(r, d, te, nv, 0.9, n)
            for r, d, te, nv in rows(a["reward"], a["done"], a["terminated"], a["next_value"])
        ]
    )
    np.testing.assert_allclose(got.reshape(expected.shape).numpy(), expected, rtol=1e-10, atol=1e-10)
    advantage = ours.nstep_advantage_estimate(0.9, n, t["value"], t["next_value"], t["reward"], t["done"], t["terminated"])
    torch.testing.assert_close(advantage, got.unsqueeze(-1) - t["value"])


def test_nstep_one_is_td0_and_long_is_td1():
    t, _ = batch((3, 40), seed=10)
    args = (t["next_value"], t["reward"], t["done"], t["terminated"])
    close(
        ours.nstep_return_estimate(0.9, 1, *args),
        torchrl_functional.td0_return_estimate(0.9, t["next_value"], t["reward"], t["terminated"]),
        atol=0,
    )
    td1 = torchrl_functional.td1_return_estimate(0.9, *args)
    for n in (40, 41, 64, 1000):
        close(ours.nstep_return_estimate(0.9, n, *args), td1)


def test_nstep_by_hand():
    # one truncated episode of 3 steps, then a terminated one of 2, then 2 unfinished steps
    reward = torch.ones(7, 1)
    done = torch.tensor([0, 0, 1, 0, 1, 0, 0]).bool().view(7, 1)
    terminated = torch.tensor([0, 0, 0, 0, 1, 0, 0]).bool().view(7, 1)
    next_value = torch.tensor([0, 0, 10.0, 0, 99, 0, 20]).view(7, 1)
    got = ours.nstep_return_estimate(0.5, 2, next_value, reward, done, terminated, time_dim=0).squeeze(-1)
    assert got.tolist() == [1.5, 1 + 0.5 + 0.25 * 10, 1 + 0.5 * 10, 1.5, 1.0, 1 + 0.5 + 0.25 * 20, 1 + 0.5 * 20]


def test_nstep_rejects_bad_n():
    t, _ = batch((2, 40))
    for n in (0, -1, 2.0, True):
        with pytest.raises(ValueError, match="n must be a positive integer"):
            ours.nstep_return_estimate(0.9, n, t["next_value"], t["reward"], t["done"])


# ----------------------------------------------------------------------------- the scan


@pytest.mark.parametrize("T", [1, 2, 3, 7, 64, 100, 257])
def test_scan_equals_sequential_recurrence(T):
    generator = torch.Generator().manual_seed(T)
    decay = torch.rand(3, T, 2, generator=generator, dtype=torch.float64) * (torch.rand(3, T, 2, generator=generator) > 0.1)
    value = torch.randn(3, T, 2, generator=generator, dtype=torch.float64)
    expected = torch.empty_like(value)
    running = torch.zeros(3, 2, dtype=torch.float64)
    for t in reversed(range(T)):
        running = value[:, t] + decay[:, t] * running
        expected[:, t] = running
    torch.testing.assert_close(ours.reverse_linear_scan(decay, value), expected, rtol=1e-12, atol=1e-12)
    # the windowed composition used by the n-step return agrees once windows cover the batch
    torch.testing.assert_close(ours._compose_windows(decay, value, T, 1)[1], expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("T", [13, 40])  # the short loop and the scan's custom backward
def test_scan_gradients_are_exact(T):
    assert (T <= ours.SHORT_SCAN) == (T == 13)
    generator = torch.Generator().manual_seed(0)
    decay = (torch.rand(2, T, 1, generator=generator, dtype=torch.float64) * 0.9).requires_grad_()
    value = torch.randn(2, T, 1, generator=generator, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda d, v: ours.reverse_linear_scan(d, v), (decay, value))
    scalar = torch.tensor(0.7, dtype=torch.float64, requires_grad=True)  # broadcast decay: summed gradient
    assert torch.autograd.gradcheck(lambda d, v: ours.reverse_linear_scan(d, v), (scalar, value))


def test_gae_gradient_equals_torchrl():
    t, _ = batch((3, 30), seed=11)
    value = t["value"].clone().requires_grad_()
    next_value = t["next_value"].clone().requires_grad_()
    weights = torch.randn_like(value)
    grads = []
    for fn in (ours.generalized_advantage_estimate, torchrl_functional.generalized_advantage_estimate):
        advantage, _ = fn(0.95, 0.9, value, next_value, t["reward"], t["done"], t["terminated"])
        grads.append(torch.autograd.grad((advantage * weights).sum(), (value, next_value)))
    for mine, theirs in zip(*grads, strict=True):
        close(mine, theirs)


def test_long_horizon_stays_exact():
    """No gamma ** -t rescaling: T = 5000 with no episode end and gamma = 0.999 is fine."""
    T = 5000
    reward = torch.ones(1, T, 1, dtype=torch.float64)
    done = torch.zeros(1, T, 1, dtype=torch.bool)
    got = ours.td1_return_estimate(0.999, torch.zeros_like(reward), reward, done).squeeze()
    expected = (1 - 0.999 ** torch.arange(T, 0, -1, dtype=torch.float64)) / (1 - 0.999)
    torch.testing.assert_close(got, expected, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("fn", ["gae", "td0", "td1", "td_lambda", "nstep"])
def test_terminated_steps_ignore_their_next_value_even_nan(fn):
    t, _ = batch((2, 40), seed=12)
    nan_next = t["next_value"].masked_fill(t["terminated"], float("nan"))
    calls = {
        "gae": lambda nv: ours.generalized_advantage_estimate(0.9, 0.8, t["value"], nv, t["reward"], t["done"], t["terminated"])[
            0
        ],
        "td0": lambda nv: ours.td0_return_estimate(0.9, nv, t["reward"], t["terminated"]),
        "td1": lambda nv: ours.td1_return_estimate(0.9, nv, t["reward"], t["done"], t["terminated"]),
        "td_lambda": lambda nv: ours.td_lambda_return_estimate(0.9, 0.8, nv, t["reward"], t["done"], t["terminated"]),
        "nstep": lambda nv: ours.nstep_return_estimate(0.9, 4, nv, t["reward"], t["done"], t["terminated"]),
    }
    torch.testing.assert_close(calls[fn](nan_next), calls[fn](t["next_value"]))


VEC = {  # TorchRL's vectorized functions and the arguments before ``done``
    "vec_generalized_advantage_estimate": ("gamma", "lmbda", "value", "next_value", "reward"),
    "vec_td1_return_estimate": ("gamma", "next_value", "reward"),
    "vec_td1_advantage_estimate": ("gamma", "value", "next_value", "reward"),
    "vec_td_lambda_return_estimate": ("gamma", "lmbda", "next_value", "reward"),
    "vec_td_lambda_advantage_estimate": ("gamma", "lmbda", "value", "next_value", "reward"),
}


@pytest.mark.parametrize("name", list(VEC))
@pytest.mark.parametrize("shape", SHAPES)
def test_torchrls_vec_names_have_its_signatures_and_numbers(name, shape):
    ours_fn, theirs_fn = getattr(ours, name), getattr(torchrl_functional, name)
    assert name in ours.__all__
    mine, theirs = inspect.signature(ours_fn).parameters, inspect.signature(theirs_fn).parameters
    assert [(p.name, p.kind, p.default) for p in mine.values()] == [(p.name, p.kind, p.default) for p in theirs.values()]
    t, _ = batch(shape)
    values = {"gamma": 0.97, "lmbda": 0.9, **t}
    args = [values[key] for key in VEC[name]] + [t["done"], t["terminated"]]
    expected, got = theirs_fn(*args), ours_fn(*args)
    for a, b in zip(
        got if isinstance(got, tuple) else (got,), expected if isinstance(expected, tuple) else (expected,), strict=True
    ):
        close(a, b, atol=1e-4)


@pytest.mark.parametrize("name", [n for n in VEC if "td" in n])
def test_torchrls_vec_names_refuse_what_torchrls_refuse(name):
    """A time-dependent gamma with ``rolling_gamma=False``: TorchRL's vectorized TD(1)/TD(lambda)
    raise NotImplementedError (its loop versions compute it); ours under the vec_ names raise the
    same, and the plain names compute TorchRL's loop numbers."""
    t, _ = batch((3, 20))
    gamma = 0.5 + torch.rand(t["reward"].shape, generator=torch.Generator().manual_seed(0)) / 2
    values = {"gamma": gamma, "lmbda": 0.9, **t}
    args = [values[key] for key in VEC[name]] + [t["done"], t["terminated"]]
    for fn in (getattr(torchrl_functional, name), getattr(ours, name)):
        with pytest.raises(NotImplementedError, match="rolling_gamma=False"):
            fn(*args, rolling_gamma=False)
    plain = name.removeprefix("vec_")
    close(
        getattr(ours, plain)(*args, rolling_gamma=False),
        getattr(torchrl_functional, plain)(*args, rolling_gamma=False),
        atol=1e-4,
    )

import numpy as np
import pytest
import torch
from torchrl.objectives.value.functional import reward2go, vec_td1_return_estimate

from pg_modules.advantages.functional import discounted_return, masked_mean, standardize
from tests.advantages.reference import karpathy_discount_rewards, mc_return_row, random_batch


def _t(x, dtype=torch.float64):
    return torch.as_tensor(x, dtype=dtype).unsqueeze(-1)


def _reference(reward, done, terminated, gamma, next_value=None, **kw):
    flat = lambda a: None if a is None else a.reshape(-1, a.shape[-1])  # noqa: E731
    rows = [
        mc_return_row(r, d, te, gamma, next_value=None if next_value is None else nv, **kw)
        for r, d, te, nv in zip(
            flat(reward),
            flat(done),
            flat(terminated),
            flat(next_value) if next_value is not None else [None] * flat(reward).shape[0],
            strict=True,
        )
    ]
    return np.stack(rows).reshape(reward.shape)


@pytest.mark.parametrize("shape", [(40,), (3, 50), (2, 3, 30)])
@pytest.mark.parametrize("reward_to_go", [True, False])
@pytest.mark.parametrize("bootstrap", [False, True])
@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_matches_numpy_reference(shape, reward_to_go, bootstrap, gamma):
    reward, done, terminated, next_value = random_batch(shape, seed=len(shape))
    nv = next_value if bootstrap else None
    expected = _reference(reward, done, terminated, gamma, nv, reward_to_go=reward_to_go)
    got = discounted_return(
        _t(reward),
        _t(done, torch.bool),
        gamma,
        terminated=_t(terminated, torch.bool),
        next_value=None if nv is None else _t(nv),
        reward_to_go=reward_to_go,
    )
    np.testing.assert_allclose(got.squeeze(-1).numpy(), expected, rtol=1e-10, atol=1e-10)


def test_several_trajectories_and_mid_episode_end_by_hand():
    # two episodes (the 2nd truncated) then one cut by the end of the batch
    reward = _t([1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    done = _t([False, True, False, True, False, False], torch.bool)
    terminated = _t([False, True, False, False, False, False], torch.bool)
    next_value = _t([0, 0, 0, 10.0, 0, 20.0])
    plain = discounted_return(reward, done, 0.5, terminated=terminated).squeeze(-1)
    assert plain.tolist() == [1.5, 1.0, 1.5, 1.0, 1.5, 1.0]
    boot = discounted_return(reward, done, 0.5, terminated=terminated, next_value=next_value).squeeze(-1)
    # terminated episode: no bootstrap; truncation and batch end: + gamma * V(next)
    assert boot.tolist() == [1.5, 1.0, 1.5 + 0.25 * 10, 1.0 + 0.5 * 10, 1.5 + 0.25 * 20, 1.0 + 0.5 * 20]
    total = discounted_return(reward, done, 0.5, terminated=terminated, reward_to_go=False).squeeze(-1)
    assert total.tolist() == [1.5, 1.5, 1.5, 1.5, 1.5, 1.5]


@pytest.mark.parametrize("shape", [(60,), (4, 60)])
def test_reward_to_go_equals_torchrl_reward2go(shape):
    reward, done, _, _ = random_batch(shape, p_truncated=0.0, seed=3)
    done[..., -1] = True  # reward2go needs every trajectory closed
    ours = discounted_return(_t(reward, torch.float32), _t(done, torch.bool), 0.95)
    theirs = reward2go(_t(reward, torch.float32), _t(done, torch.bool), 0.95)
    torch.testing.assert_close(ours, theirs, rtol=1e-5, atol=1e-5)


def test_bootstrapped_return_equals_torchrl_td1_return():
    reward, done, terminated, next_value = random_batch((4, 80), seed=5)
    args = dict(terminated=_t(terminated, torch.bool), next_value=_t(next_value))
    ours = discounted_return(_t(reward), _t(done, torch.bool), 0.97, **args)
    theirs = vec_td1_return_estimate(
        0.97, _t(next_value), _t(reward), _t(done, torch.bool), terminated=_t(terminated, torch.bool)
    )
    torch.testing.assert_close(ours, theirs.to(ours.dtype), rtol=1e-4, atol=1e-5)  # TorchRL computes in float32


def test_reset_on_reward_matches_karpathy():
    rng = np.random.default_rng(0)
    reward = np.where(rng.random(300) < 0.05, rng.choice([-1.0, 1.0], 300), 0.0)
    done = np.zeros(300, dtype=bool)
    ours = discounted_return(_t(reward), _t(done, torch.bool), 0.99, reset_on_reward=True).squeeze(-1)
    np.testing.assert_allclose(ours.numpy(), karpathy_discount_rewards(reward, 0.99), rtol=1e-12)
    reference = mc_return_row(reward, done, done, 0.99, reset_on_reward=True)
    np.testing.assert_allclose(ours.numpy(), reference, rtol=1e-12)


def test_time_dim_layouts_agree():
    reward, done, terminated, _ = random_batch((3, 25), seed=7)
    a = discounted_return(_t(reward), _t(done, torch.bool), 0.9, terminated=_t(terminated, torch.bool))
    b = discounted_return(
        _t(reward).transpose(0, 1),
        _t(done, torch.bool).transpose(0, 1),
        0.9,
        terminated=_t(terminated, torch.bool).transpose(0, 1),
        time_dim=0,
    )
    torch.testing.assert_close(a, b.transpose(0, 1))


def test_standardize_ignores_masked_entries():
    x = torch.tensor([1.0, 2.0, 3.0, 1000.0])
    mask = torch.tensor([True, True, True, False])
    out = standardize(x, mask)
    assert out[3] == 0
    torch.testing.assert_close(masked_mean(out, mask), torch.tensor(0.0))
    torch.testing.assert_close(out[:3], standardize(x[:3]))


def test_shape_mismatch_raises():
    with pytest.raises(ValueError, match="share a shape"):
        discounted_return(torch.zeros(3, 1), torch.zeros(4, 1, dtype=torch.bool), 0.9)

import pytest
import torch

from pg_modules.objectives import ClipPPOLoss, PPOLoss
from tests.objectives.contract import LossContract, run
from tests.objectives.models import OBS, continuous_actor, discrete_actor, state_value


class TestClipPPOContract(LossContract):
    loss_class = ClipPPOLoss


@pytest.mark.filterwarnings("ignore:No target network updater")
class TestClipPPOContinuousContract(TestClipPPOContract):
    """TanhNormal, asymmetric clipping, the PPO-EWMA proximal policy, a ratio cap, normalised advantages."""

    loss_kwargs = {"clip_epsilon": (0.1, 0.3), "delay_actor": True, "max_importance_ratio": 2.0, "normalize_advantage": True}

    def actor(self, in_key="observation", n_in=OBS):
        return continuous_actor(in_key, n_in)

    def test_functional_false_gives_the_same_losses(self):
        with pytest.raises(ValueError, match="delay_actor=True requires functional=True"):
            self.make_loss(functional=False)


class TestPPOContract(TestClipPPOContract):
    loss_class = PPOLoss
    loss_kwargs = {"clip_value": 0.3}

    def make_batch(self):
        batch = super().make_batch()
        batch.set("state_value", torch.randn(*batch.shape, 1))
        batch.set(("next", "state_value"), torch.randn(*batch.shape, 1))
        return batch


def _batch():
    return TestClipPPOContract().make_batch()


def test_clip_value_true_takes_clip_epsilon():
    loss = ClipPPOLoss(discrete_actor(), state_value(), clip_epsilon=0.1, clip_value=True)
    assert float(loss.clip_value) == pytest.approx(0.1) and "value_clip_fraction" in loss.out_keys
    assert ClipPPOLoss(discrete_actor(), state_value(), clip_value=False).clip_value is None
    with pytest.raises(ValueError, match="asymmetric"):
        ClipPPOLoss(discrete_actor(), state_value(), clip_epsilon=(0.1, 0.2), clip_value=True)
    with pytest.raises(ValueError, match="clip_value must be a float"):
        PPOLoss(discrete_actor(), state_value(), clip_value=True)


def test_clip_epsilon_flavours_are_scheduled_by_their_own_buffers():
    loss = ClipPPOLoss(discrete_actor(), state_value())
    loss.clip_epsilon = 0.1
    assert float(loss.clip_epsilon) == pytest.approx(0.1)
    with pytest.raises(AttributeError, match="clip_epsilon"):
        loss.clip_epsilon_low = 0.1
    loss = ClipPPOLoss(discrete_actor(), state_value(), clip_epsilon=(0.1, 0.3))
    with pytest.raises(AttributeError, match="clip_epsilon_low"):
        loss.clip_epsilon = 0.1


def test_no_critic_needs_the_advantage_in_the_input():
    loss = ClipPPOLoss(discrete_actor(), None)  # critic_coeff None: no critic loss, as in TorchRL
    assert "loss_critic" not in loss.out_keys
    batch = _batch()
    with pytest.raises(RuntimeError, match="Critic network is not specified"):
        loss(batch)
    batch.set("advantage", torch.randn(*batch.shape, 1))
    assert "loss_critic" not in run(loss, batch).keys()
    with pytest.raises(TypeError, match="Missing positional arguments"):
        ClipPPOLoss(discrete_actor(), None, critic_coeff=1.0)


def test_critic_coeff_zero_drops_the_critic_loss():
    loss = ClipPPOLoss(discrete_actor(), state_value(), critic_coeff=0)
    assert loss.critic_coeff is None and "loss_critic" not in run(loss, _batch()).keys()


def test_advantage_without_trailing_dim_is_refused():
    loss = ClipPPOLoss(discrete_actor(), state_value())
    batch = _batch()[0]  # [T]: a flat [T] advantage against [T, 1] ratios
    batch.set("advantage", torch.randn(*batch.shape))
    batch.set("value_target", torch.randn(*batch.shape, 1))
    with pytest.raises(ValueError, match="outer product"):
        loss(batch)


def test_ratio_cap_bounds_the_behaviour_ratio():
    loss = ClipPPOLoss(discrete_actor(), state_value(), max_importance_ratio=1.5)
    batch = _batch()
    batch.set("action_log_prob", batch["action_log_prob"] - 3.0)  # stale data: ratios near e^3
    assert float(run(loss, batch)["max_ratio"]) <= 1.5 + 1e-5


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"normalize_advantage": True, "advantage_norm": object()}, ValueError, "mutually exclusive"),
        ({"max_importance_ratio": 0.0}, ValueError, "max_importance_ratio"),
        ({"value_key": "v"}, RuntimeError, "set_keys"),
        ({"gamma": 0.9}, TypeError, "make_value_estimator"),
        ({"clip_epsilon": (0.1, 0.2, 0.3)}, ValueError, "length 2"),
        ({"clip_epsilon": (1.0, 0.2)}, ValueError, "low must be < 1"),
        ({"entropy_coeff": "0.1"}, TypeError, "entropy_coeff must be a float or a Mapping"),
    ],
)
def test_bad_arguments_fail_as_in_torchrl(kwargs, error, match):
    with pytest.raises(error, match=match):
        ClipPPOLoss(discrete_actor(), state_value(), **kwargs)


def test_missing_behaviour_log_prob_raises():
    loss = ClipPPOLoss(discrete_actor(), state_value())
    with pytest.raises(KeyError, match="action_log_prob"):
        loss(_batch().exclude("action_log_prob"))


def test_explained_variance_is_undefined_not_extreme_on_degenerate_batches():
    """A batch of one row, or constant targets: the targets' variance is 0 and dividing by eps
    reports 1.0 or about -1e7 (TorchRL's formula); ours says nan, as SB3 and CleanRL do."""
    critic = state_value()
    loss = ClipPPOLoss(discrete_actor(), critic)
    data = _batch()
    data["advantage"], data["value_target"] = torch.randn(*data.shape, 1), torch.randn(*data.shape, 1)
    ev = loss(data)["explained_variance"]
    value = critic(data.select("observation"))["state_value"]
    target = data["value_target"]
    expected = 1 - (target - value).var(0, correction=0) / target.var(0, correction=0)
    torch.testing.assert_close(ev, expected.detach())
    assert torch.isnan(loss(data[:1])["explained_variance"]).all()
    constant = data.clone()
    constant["value_target"] = torch.full_like(target, 3.0)
    assert torch.isnan(loss(constant)["explained_variance"]).all()

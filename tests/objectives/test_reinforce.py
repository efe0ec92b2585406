import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Bounded, Categorical
from torchrl.objectives.utils import ValueEstimators
from torchrl.objectives.value import GAE as TorchRLGAE

from pg_modules.advantages import GAE, MonteCarloReturn
from pg_modules.modules import bernoulli_actor, categorical_actor, gaussian_actor, tanh_normal_actor
from pg_modules.objectives import ReinforceLoss
from tests.objectives.contract import LossContract, run
from tests.objectives.models import OBS, continuous_actor, discrete_actor, state_value, transitions


class TestReinforceContract(LossContract):
    loss_class = ReinforceLoss
    loss_kwargs = {"entropy_coeff": 0.01}


@pytest.mark.filterwarnings("ignore:No target network updater")
class TestReinforceContinuousContract(TestReinforceContract):
    """TanhNormal: the entropy bonus is TorchRL's sampled estimate; delay_value's target critic."""

    loss_kwargs = {"entropy_coeff": 0.01, "delay_value": True, "clip_value": 0.5}

    def actor(self, in_key="observation", n_in=OBS):
        return continuous_actor(in_key, n_in)

    def make_batch(self):
        batch = super().make_batch()
        # clip_value clips around the input's V(s) (the estimator reuses the stored values too)
        batch.set("state_value", torch.randn(*batch.shape, 1))
        batch.set(("next", "state_value"), torch.randn(*batch.shape, 1))
        return batch

    def test_functional_false_gives_the_same_losses(self):
        pytest.skip("delay_value needs functional=True")


class TestReinforceWithoutCriticContract(TestReinforceContract):
    has_critic = False
    precomputed_keys = ("advantage",)

    def test_enum_estimators_need_a_critic(self):
        with pytest.raises(NotImplementedError, match="critic"):
            self.make_loss().make_value_estimator(ValueEstimators.GAE)

    def test_default_estimator_is_monte_carlo(self):
        loss = self.make_loss()
        assert isinstance(loss.value_estimator, MonteCarloReturn) and loss.value_type is MonteCarloReturn


def test_default_estimator_with_a_critic_is_torchrls_default_ours():
    loss = ReinforceLoss(discrete_actor(), state_value())
    assert loss.value_type is ValueEstimators.GAE
    assert type(loss.value_estimator) is GAE  # pg_modules.advantages.GAE
    assert float(loss.value_estimator.gamma) == pytest.approx(0.99) and float(loss.value_estimator.lmbda) == pytest.approx(0.95)


def test_outputs_are_torchrls_without_extras():
    loss = ReinforceLoss(discrete_actor(), state_value())
    batch = TestReinforceContract().make_batch()
    assert sorted(loss(batch).keys()) == ["loss_actor", "loss_value"]
    loss_actor, loss_value = loss(**{"_".join(k) if isinstance(k, tuple) else k: batch.get(k) for k in loss.in_keys})
    assert loss_actor.shape == loss_value.shape == torch.Size([])


def test_loss_is_minus_logprob_times_advantage():
    loss = ReinforceLoss(discrete_actor())
    batch = TestReinforceContract().make_batch()
    batch.set("advantage", torch.randn(*batch.shape, 1))
    out = loss(batch)
    logp = loss.actor_network.get_dist(batch).log_prob(batch["action"])
    torch.testing.assert_close(out["loss_actor"], -(logp * batch["advantage"].squeeze(-1)).mean())


def test_accepts_torchrl_estimator_instance_and_ours():
    loss = ReinforceLoss(discrete_actor(), state_value())
    gae = TorchRLGAE(gamma=0.9, lmbda=0.95, value_network=loss.critic_network)
    loss.make_value_estimator(gae)
    assert loss.value_estimator is gae
    loss.make_value_estimator(MonteCarloReturn(gamma=0.5, baseline="batch_mean"))
    assert loss.value_estimator.gamma == 0.5
    loss.make_value_estimator(MonteCarloReturn, gamma=0.7)
    assert loss.value_estimator.baseline == "value"  # with a critic, the learned baseline by default
    loss.make_value_estimator("tdlambda", lmbda=0.5)  # TorchRL's string aliases
    assert float(loss.value_estimator.lmbda) == 0.5


def test_estimates_stay_in_the_input_and_are_reused(monkeypatch):
    """As TorchRL's ReinforceLoss: a second call on the same batch reuses the estimates."""
    loss = ReinforceLoss(discrete_actor(), state_value())
    batch = TestReinforceContract().make_batch()
    first = loss(batch)
    assert "advantage" in batch.keys() and "value_target" in batch.keys()
    monkeypatch.setattr(loss.value_estimator, "forward", lambda *a, **k: pytest.fail("estimated twice"))
    torch.testing.assert_close(loss(batch)["loss_actor"], first["loss_actor"])


def test_masked_padding_does_not_count():
    loss = ReinforceLoss(discrete_actor())
    batch = TestReinforceContract().make_batch()
    batch["next", "done"][:, 7] = True
    masked = batch.clone()
    mask = torch.ones(*batch.shape, dtype=torch.bool)
    mask[:, 8:] = False
    masked.set(("collector", "mask"), mask)
    masked["next", "reward"][:, 8:] = 1e6
    torch.testing.assert_close(loss(masked)["loss_actor"], loss(batch[:, :8].clone())["loss_actor"])


def _analytic_case(head):
    """One step, a linear policy without bias, the seed's update rule as expected gradient."""
    torch.manual_seed(0)
    x = torch.randn(6, 5)  # 6 independent one-step episodes, 5 features
    G = torch.randn(6)
    if head == "bernoulli":
        linear = nn.Linear(5, 1, bias=False)
        actor = bernoulli_actor(linear, Categorical(2))
        action = torch.randint(2, (6,))
    else:
        linear = nn.Linear(5, 3, bias=False)
        actor = categorical_actor(linear, Categorical(3))
        action = torch.randint(3, (6,))
    batch = TensorDict(
        {
            "observation": x,
            "action": action,
            "advantage": G.unsqueeze(-1),
            "next": {
                "reward": G.unsqueeze(-1),
                "done": torch.ones(6, 1, dtype=torch.bool),
                "terminated": torch.ones(6, 1, dtype=torch.bool),
            },
        },
        [6],
    )
    return linear, actor, batch, x, G, action


def test_gradient_equals_seed_update_bernoulli():
    """Seed: w_i += eta * G * x_i * (t - y) with y = sigmoid(w.x), t = 1 for the sampled 'UP'."""
    linear, actor, batch, x, G, action = _analytic_case("bernoulli")
    ReinforceLoss(actor, reduction="sum")(batch)["loss_actor"].backward()
    y = torch.sigmoid(x @ linear.weight.detach().T).squeeze(-1)
    ascent = (G * (action.float() - y)) @ x  # sum over samples of G * x * (t - y)
    torch.testing.assert_close(-linear.weight.grad.squeeze(0), ascent)


def test_gradient_equals_seed_update_softmax():
    """Seed: w_ik += eta * G * x_i * (t_k - y_k) with y = softmax(W x) and t the one-hot action."""
    linear, actor, batch, x, G, action = _analytic_case("softmax")
    ReinforceLoss(actor, reduction="sum")(batch)["loss_actor"].backward()
    y = torch.softmax(x @ linear.weight.detach().T, -1)
    t = torch.nn.functional.one_hot(action, 3).float()
    torch.testing.assert_close(-linear.weight.grad, ((t - y) * G.unsqueeze(-1)).T @ x)


def test_gaussian_head_trains_sigma():
    actor = gaussian_actor(nn.Linear(OBS, 2), Bounded(-1, 1, (2,)), sigma="learned")
    loss = ReinforceLoss(actor)
    batch = transitions((2, 6))
    batch.set("action", torch.rand(2, 6, 2) * 2 - 1)
    loss(batch)["loss_actor"].backward()
    sigma_grads = [p.grad for n, p in loss.named_parameters() if "log_sigma" in n]
    assert sigma_grads and sigma_grads[0].abs().sum() > 0


def test_entropy_bonus_of_tanh_normal_pushes_sigma_up():
    """TanhNormal has no closed-form entropy: the sample estimate must still carry its gradient."""
    actor = tanh_normal_actor(nn.Linear(OBS, 4), Bounded(-1, 1, (2,)))
    loss = ReinforceLoss(actor, entropy_coeff=1.0, samples_mc_entropy=4)
    batch = transitions((4, 50))
    batch.set("action", torch.rand(4, 50, 2) * 1.8 - 0.9)
    run(loss, batch)["loss_entropy"].backward()
    bias = loss.actor_network_params.get(("module", "0", "module", "0", "bias"))
    # NormalParamExtractor: outputs 2..3 map to the scale; more entropy means a larger scale
    assert bias.grad[2:].sum() < 0


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"reduction": "avg"}, ValueError, "reduction"),
        ({"loss_critic_type": "huber"}, ValueError, "loss_critic_type"),
        ({"gamma": 0.9}, TypeError, "make_value_estimator"),
        ({"advantage_key": "adv"}, RuntimeError, "set_keys"),
        ({"value_target_key": "vt"}, RuntimeError, "set_keys"),
        ({"delay_value": True, "functional": False}, RuntimeError, "delay_value"),
        ({"clip_value": True}, ValueError, "clip_value must be a float"),
    ],
)
def test_bad_arguments_fail_as_in_torchrl(kwargs, error, match):
    with pytest.raises(error, match=match):
        ReinforceLoss(discrete_actor(), state_value(), **kwargs)


def test_deprecated_network_aliases():
    actor, critic = discrete_actor(), state_value()
    loss = ReinforceLoss(None, actor=actor, critic=critic)
    assert loss.actor_network is actor and loss.critic_network is critic


def test_schedulable_buffers_are_updated_in_place():
    loss = ReinforceLoss(discrete_actor(), state_value(), clip_value=0.5, entropy_coeff=0.1)
    loss.clip_value = 0.2
    loss.entropy_coeff = 0.05
    assert "clip_value" in dict(loss.named_buffers()) and float(loss.clip_value) == pytest.approx(0.2)
    assert float(loss.entropy_coeff) == pytest.approx(0.05)

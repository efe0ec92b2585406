import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Bounded, Categorical
from torchrl.objectives.value import GAE

from pg_modules.advantages import MonteCarloReturn
from pg_modules.modules import bernoulli_actor, categorical_actor, gaussian_actor, value_critic
from pg_modules.objectives import ReinforceLoss
from tests.advantages.test_monte_carlo import make_batch as make_transitions
from tests.objectives.contract import LossContract

OBS, N_ACTIONS = 4, 3


def discrete_batch(shape=(3, 12)):
    td = make_transitions(shape, OBS)
    td.set("action", torch.randint(N_ACTIONS, shape))
    return td


class TestReinforceContract(LossContract):
    def make_loss(self, critic=True, **kwargs):
        torch.manual_seed(1)
        actor = categorical_actor(nn.Sequential(nn.Linear(OBS, 8), nn.Tanh(), nn.Linear(8, N_ACTIONS)), Categorical(N_ACTIONS))
        value = value_critic(nn.Sequential(nn.Linear(OBS, 8), nn.Tanh(), nn.Linear(8, 1))) if critic else None
        return ReinforceLoss(actor, value, entropy_coeff=0.01, **kwargs)

    def make_batch(self):
        torch.manual_seed(2)
        return discrete_batch()

    actor_loss_keys = ("loss_actor", "loss_entropy")


class TestReinforceWithoutCriticContract(TestReinforceContract):
    def make_loss(self, critic=False, **kwargs):
        return super().make_loss(critic=False, **kwargs)

    def test_critic_loss_reaches_only_critic_params(self):
        assert "loss_critic" not in self.make_loss()(self.make_batch()).keys()

    def test_every_value_estimator_works_or_raises_not_implemented(self):
        super().test_every_value_estimator_works_or_raises_not_implemented()
        loss = self.make_loss()
        with pytest.raises(NotImplementedError, match="critic"):
            from torchrl.objectives.utils import ValueEstimators

            loss.make_value_estimator(ValueEstimators.GAE)


def test_loss_is_minus_logprob_times_advantage():
    loss = TestReinforceContract().make_loss(critic=False)
    batch = discrete_batch()
    batch.set("advantage", torch.randn(3, 12, 1))
    out = loss(batch)
    logp = loss.actor_network.get_dist(batch).log_prob(batch["action"])
    torch.testing.assert_close(out["loss_actor"], -(logp * batch["advantage"].squeeze(-1)).mean())


def test_accepts_torchrl_estimator_instance_and_our_estimator():
    loss = TestReinforceContract().make_loss()
    gae = GAE(gamma=0.9, lmbda=0.95, value_network=loss.critic_network)
    loss.make_value_estimator(gae)
    assert loss.value_estimator is gae
    loss.make_value_estimator(MonteCarloReturn(gamma=0.5, baseline="batch_mean"))
    assert loss.value_estimator.gamma == 0.5
    loss.make_value_estimator(MonteCarloReturn, gamma=0.7)
    assert loss.value_estimator.baseline == "value"  # with a critic, the learned baseline by default


def test_masked_padding_does_not_count():
    loss = TestReinforceContract().make_loss(critic=False)
    batch = discrete_batch()
    batch["next", "done"][:, 7] = True
    masked = batch.clone()
    mask = torch.ones(3, 12, dtype=torch.bool)
    mask[:, 8:] = False
    masked.set(("collector", "mask"), mask)
    masked["next", "reward"][:, 8:] = 1e6
    out_masked = loss(masked)
    out_plain = loss(batch[:, :8].clone())
    torch.testing.assert_close(out_masked["loss_actor"], out_plain["loss_actor"])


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
        {"observation": x, "action": action, "advantage": G.unsqueeze(-1),
         "next": {"reward": G.unsqueeze(-1), "done": torch.ones(6, 1, dtype=torch.bool), "terminated": torch.ones(6, 1, dtype=torch.bool)}},
        [6],
    )
    return linear, actor, batch, x, G, action


def test_gradient_equals_seed_update_bernoulli():
    """Seed: w_i += eta * G * x_i * (t - y) with y = sigmoid(w.x), t = 1 for the sampled 'UP'."""
    linear, actor, batch, x, G, action = _analytic_case("bernoulli")
    loss = ReinforceLoss(actor, reduction="sum")
    loss(batch)["loss_actor"].backward()
    y = torch.sigmoid(x @ linear.weight.detach().T).squeeze(-1)
    t = action.float()
    ascent = (G * (t - y)) @ x  # sum over samples of G * x * (t - y)
    torch.testing.assert_close(-linear.weight.grad.squeeze(0), ascent)


def test_gradient_equals_seed_update_softmax():
    """Seed: w_ik += eta * G * x_i * (t_k - y_k) with y = softmax(W x) and t the one-hot action."""
    linear, actor, batch, x, G, action = _analytic_case("softmax")
    loss = ReinforceLoss(actor, reduction="sum")
    loss(batch)["loss_actor"].backward()
    y = torch.softmax(x @ linear.weight.detach().T, -1)
    t = torch.nn.functional.one_hot(action, 3).float()
    ascent = ((t - y) * G.unsqueeze(-1)).T @ x  # [k, i]
    torch.testing.assert_close(-linear.weight.grad, ascent)


def test_gaussian_head_trains_sigma():
    actor = gaussian_actor(nn.Linear(OBS, 2), Bounded(-1, 1, (2,)), sigma="learned")
    loss = ReinforceLoss(actor)
    batch = make_transitions((2, 6), OBS)
    batch.set("action", torch.rand(2, 6, 2) * 2 - 1)
    loss(batch)["loss_actor"].backward()
    sigma_grads = [p.grad for n, p in loss.named_parameters() if "log_sigma" in n]
    assert sigma_grads and sigma_grads[0].abs().sum() > 0


def test_entropy_bonus_of_tanh_normal_pushes_sigma_up():
    """TanhNormal has no closed-form entropy: the sample estimate must still carry its gradient."""
    from pg_modules.modules import tanh_normal_actor

    actor = tanh_normal_actor(nn.Linear(OBS, 4), Bounded(-1, 1, (2,)))
    loss = ReinforceLoss(actor, entropy_coeff=1.0)
    batch = make_transitions((4, 50), OBS)
    batch.set("action", torch.rand(4, 50, 2) * 1.8 - 0.9)
    loss(batch)["loss_entropy"].backward()
    bias = loss.actor_network_params.get(("module", "0", "module", "0", "bias"))
    # NormalParamExtractor: outputs 2..3 map to the scale; more entropy means a larger scale
    assert bias.grad[2:].sum() < 0


@pytest.mark.parametrize("kwargs, match", [({"reduction": "avg"}, "reduction"), ({"loss_critic_type": "huber"}, "loss_critic_type")])
def test_bad_arguments(kwargs, match):
    actor = categorical_actor(nn.Linear(OBS, 2), Categorical(2))
    with pytest.raises(ValueError, match=match):
        ReinforceLoss(actor, **kwargs)

import pytest
import torch
from torch import nn
from torchrl.data import Bounded, Categorical, OneHot
from torchrl.objectives.utils import ValueEstimators

from pg_modules.advantages import MonteCarloReturn
from pg_modules.modules import action_value_critic, bernoulli_actor, categorical_actor, gaussian_actor
from pg_modules.objectives import QActorCriticLoss, SarsaTarget
from pg_modules.objectives.qac import action_probs, chosen_action_value
from tests.objectives.contract import LossContract, run
from tests.objectives.models import (
    ACT_DIM,
    N_ACTIONS,
    OBS,
    action_value,
    batch_for,
    continuous_actor,
    discrete_actor,
    mlp,
    state_action_value,
    transitions,
    with_actions,
)


class TestQACContract(LossContract):
    loss_class = QActorCriticLoss
    loss_kwargs = {"gamma": 0.9, "entropy_coeff": 0.01}
    precomputed_keys = ("value_target",)

    def critic(self, in_key="observation", n_in=OBS):
        return action_value(in_key, n_in)


class TestQACOneHotContract(TestQACContract):
    """One-hot actions (TorchRL's GymEnv default), Q(s, .) indexed with them; Q target network."""

    loss_kwargs = {"gamma": 0.9, "delay_qvalue": True}
    pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

    def actor(self, in_key="observation", n_in=OBS):
        return categorical_actor(mlp(n_in, N_ACTIONS), OneHot(N_ACTIONS), in_key)

    def test_functional_false_gives_the_same_losses(self):
        with pytest.raises(RuntimeError, match="delay_qvalue"):
            self.make_loss(functional=False)


class TestQACContinuousContract(TestQACContract):
    """Q(s, a) on [observation, action]; a' ~ pi(.|s') where the batch lacks it."""

    renamed_fields = ("reward",)  # the critic reads "action" itself

    def actor(self, in_key="observation", n_in=OBS):
        return continuous_actor(in_key, n_in)

    def critic(self, in_key="observation", n_in=OBS):
        return state_action_value(in_key, n_in)


def _discrete():
    torch.manual_seed(0)
    actor, q = discrete_actor(), action_value()
    return actor, q, batch_for(actor)


def _reference_target(batch, actor, q, gamma, mask=None):
    """Step-by-step SARSA / expected-SARSA target, the lecture's rule."""
    with torch.no_grad():
        q_next = q(batch.get("next").select("observation").clone())["action_value"]
        probs = actor.get_dist(batch.get("next").select("observation").clone()).probs
    reward, done, term = (batch["next", k].squeeze(-1) for k in ("reward", "done", "terminated"))
    action = batch["action"]
    B, T = batch.shape
    target = torch.empty(B, T)
    for b in range(B):
        for t in range(T):
            if term[b, t]:
                target[b, t] = reward[b, t]
                continue
            in_batch = t < T - 1 and not done[b, t] and (mask is None or bool(mask[b, t + 1]))
            boot = q_next[b, t, action[b, t + 1]] if in_batch else (probs[b, t] * q_next[b, t]).sum()
            target[b, t] = reward[b, t] + gamma * boot
    return target.unsqueeze(-1)


def test_sarsa_target_follows_the_trajectory_and_the_policy_where_the_batch_ends():
    actor, q, batch = _discrete()
    assert batch["next", "terminated"].any() and (batch["next", "done"] & ~batch["next", "terminated"]).any()
    out = SarsaTarget(gamma=0.9, qvalue_network=q, actor_network=actor)(batch.clone())
    torch.testing.assert_close(out["value_target"], _reference_target(batch, actor, q, 0.9))
    assert not out["value_target"].requires_grad


def test_sarsa_target_treats_padding_as_a_batch_end():
    actor, q, batch = _discrete()
    mask = torch.ones(batch.shape, dtype=torch.bool)
    mask[:, 9:] = False
    batch.set(("collector", "mask"), mask)
    out = SarsaTarget(gamma=0.9, qvalue_network=q, actor_network=actor)(batch.clone())
    torch.testing.assert_close(out["value_target"][:, :9], _reference_target(batch, actor, q, 0.9, mask)[:, :9])


def test_continuous_target_samples_the_policy_where_the_batch_ends():
    torch.manual_seed(0)
    # a nearly deterministic policy: a' ~ pi(.|s') is its mean
    actor = gaussian_actor(mlp(OBS, ACT_DIM), Bounded(-1.0, 1.0, (ACT_DIM,)), sigma="fixed", init_sigma=1e-6)
    q = state_action_value()
    batch = with_actions(transitions(), actor)
    out = SarsaTarget(gamma=0.9, qvalue_network=q, actor_network=actor)(batch.clone())
    nxt = batch.get("next").select("observation").clone()
    with torch.no_grad():
        mean_action = actor.get_dist(nxt.clone()).mean.clamp(-1, 1)
        stored_next = batch["action"].roll(-1, 1)
        reward, done, term = (batch["next", k] for k in ("reward", "done", "terminated"))
        in_batch = ~done.squeeze(-1)
        in_batch[:, -1] = False
        action = torch.where(in_batch.unsqueeze(-1), stored_next, mean_action)
        expected = reward + 0.9 * (~term) * q(nxt.set("action", action))["state_action_value"]
    torch.testing.assert_close(out["value_target"], expected, atol=1e-4, rtol=1e-4)


def test_losses_are_the_lectures_updates():
    """Actor: -log pi(a|s) Q(s, a) with Q detached; critic: the squared SARSA TD error."""
    actor, q, batch = _discrete()
    loss = QActorCriticLoss(actor, q, gamma=0.9, reduction="none")
    out = loss(batch.clone())
    with torch.no_grad():
        q_sa = chosen_action_value(q(batch.select("observation").clone())["action_value"], batch["action"])
        log_prob = actor.get_dist(batch.select("observation").clone()).log_prob(batch["action"])
    delta = _reference_target(batch, actor, q, 0.9) - q_sa
    torch.testing.assert_close(out["loss_critic"], delta.squeeze(-1) ** 2)
    torch.testing.assert_close(out["loss_objective"], -log_prob * q_sa.squeeze(-1))


def test_critic_gradient_is_the_semi_gradient_td_update():
    """theta += alpha * delta * grad Q: the target is a constant for the gradient."""
    torch.manual_seed(0)
    actor = discrete_actor()
    linear = nn.Linear(OBS, N_ACTIONS)
    q = action_value_critic(linear)
    batch = batch_for(actor)
    loss = QActorCriticLoss(actor, q, gamma=0.9, reduction="sum", loss_critic_type="l2")
    loss(batch.clone())["loss_critic"].backward()
    delta = (
        _reference_target(batch, actor, q, 0.9) - chosen_action_value(linear(batch["observation"]), batch["action"])
    ).detach()
    one_hot = nn.functional.one_hot(batch["action"], N_ACTIONS).float()
    expected = -2 * torch.einsum("bt,bta,bto->ao", delta.squeeze(-1), one_hot, batch["observation"])
    torch.testing.assert_close(linear.weight.grad, expected)


def test_two_action_bernoulli_policy_gives_its_expectation():
    torch.manual_seed(0)
    actor = bernoulli_actor(nn.Linear(OBS, 1), Categorical(2))
    q = action_value_critic(nn.Linear(OBS, 2))
    batch = batch_for(actor)
    out = run(QActorCriticLoss(actor, q), batch)
    assert torch.isfinite(out["loss_critic"])
    probs = action_probs(actor.get_dist(batch.select("observation").clone()), 2)
    torch.testing.assert_close(probs.sum(-1), torch.ones(batch.shape))


def test_monte_carlo_targets_plug_in():
    actor, q, batch = _discrete()
    loss = QActorCriticLoss(actor, q, gamma=0.5).make_value_estimator(MonteCarloReturn)
    assert float(loss.value_estimator.gamma) == 0.5 and loss.value_estimator.value_network is None
    target = MonteCarloReturn(gamma=0.5)(batch.clone())["value_target"]
    with torch.no_grad():
        q_sa = chosen_action_value(q(batch.select("observation").clone())["action_value"], batch["action"])
    torch.testing.assert_close(loss(batch.clone())["loss_critic"], ((target - q_sa) ** 2).mean())


def test_torchrl_estimators_are_refused():
    actor, q, _ = _discrete()
    for value_type in ValueEstimators:
        with pytest.raises(NotImplementedError):
            QActorCriticLoss(actor, q).make_value_estimator(value_type)


@pytest.mark.filterwarnings("ignore:No target network updater")
def test_delay_qvalue_bootstraps_from_the_target_parameters():
    actor, q, batch = _discrete()
    delayed = QActorCriticLoss(actor, q, delay_qvalue=True)
    fresh = QActorCriticLoss(actor, q)
    before = fresh(batch.clone())["loss_critic"]
    with torch.no_grad():
        for p in q.parameters():
            p.add_(0.5)  # the online critic moves, the target one stays
    delayed_td, fresh_td = batch.clone(), batch.clone()
    delayed._estimate(delayed_td)
    fresh._estimate(fresh_td)
    assert not torch.allclose(delayed_td["value_target"], fresh_td["value_target"])
    assert not torch.allclose(fresh(batch.clone())["loss_critic"], before)


def test_needs_both_networks():
    with pytest.raises(TypeError, match="qvalue_network"):
        QActorCriticLoss(discrete_actor(), None)

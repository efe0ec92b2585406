import pytest
import torch
from torchrl.modules import PercentileValueNorm

from pg_modules.advantages import TD0, MonteCarloReturn, NStep
from pg_modules.objectives import A2CLoss, ClipPPOLoss, ReinforceLoss, total_loss
from tests.objectives.contract import LossContract, run
from tests.objectives.models import OBS, continuous_actor, discrete_actor, state_value


class TestA2CContract(LossContract):
    loss_class = A2CLoss


class TestA2CContinuousContract(TestA2CContract):
    """TanhNormal (sampled entropy), clipped critic, an advantage rescaled by a ValueNorm."""

    def make_loss(self, **kwargs):
        kwargs.setdefault("advantage_norm", PercentileValueNorm())
        return super().make_loss(clip_value=0.5, loss_critic_type="l2", **kwargs)

    def actor(self, in_key="observation", n_in=OBS):
        return continuous_actor(in_key, n_in)

    def test_state_dict_round_trip(self):
        pytest.skip("the ValueNorm's statistics change at every training-mode call")


def test_critic_coeff_none_drops_the_critic_loss_and_its_inputs():
    loss = A2CLoss(discrete_actor(), state_value("critic_obs"), critic_coeff=None)
    assert loss.out_keys == ["loss_objective", "entropy", "loss_entropy"]
    assert "critic_obs" not in loss.in_keys


def test_entropy_coeff_zero_turns_the_bonus_off():
    loss = A2CLoss(discrete_actor(), state_value(), entropy_coeff=0.0)
    assert not loss.entropy_bonus and loss.out_keys == ["loss_objective", "loss_critic"]


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"entropy_coef": 0.1}, TypeError, "entropy_coeff"),
        ({"critic_coef": 0.1}, TypeError, "critic_coeff"),
        ({"gamma": 0.9}, TypeError, "make_value_estimator"),
        ({"advantage_key": "adv"}, RuntimeError, "set_keys"),
        ({"clip_value": True}, ValueError, "clip_value must be a float"),
        ({"entropy_coeff": [0.1]}, TypeError, "entropy_coeff must be a float or a Mapping"),
    ],
)
def test_bad_arguments_fail_as_in_torchrl(kwargs, error, match):
    with pytest.raises(error, match=match):
        A2CLoss(discrete_actor(), state_value(), **kwargs)


def test_missing_critic_raises_as_in_torchrl():
    with pytest.raises(TypeError, match="Missing positional arguments"):
        A2CLoss(discrete_actor())


def test_stored_action_with_grad_is_refused():
    loss = A2CLoss(discrete_actor(), state_value())
    batch = TestA2CContract().make_batch()
    batch.set("action", torch.randn(*batch.shape, requires_grad=True))
    with pytest.raises(RuntimeError, match="tensordict stored action requires grad"):
        loss(batch)


@pytest.mark.parametrize("loss_class", [ReinforceLoss, A2CLoss, ClipPPOLoss])
@pytest.mark.parametrize(
    "estimator, hyperparams",
    [
        (NStep, {"gamma": 0.9, "n": 3}),
        (MonteCarloReturn, {"gamma": 0.9, "baseline": "value"}),  # a critic makes it MonteCarloReturn's default
        (TD0, {"gamma": 0.9, "critic_target": "mc"}),
    ],
)
def test_our_estimator_classes_plug_into_every_loss(loss_class, estimator, hyperparams):
    """Built from their class, they get the loss's critic as value network (MonteCarloReturn: as baseline)."""
    loss = loss_class(discrete_actor(), state_value())
    loss.make_value_estimator(estimator, **{k: v for k, v in hyperparams.items() if k != "baseline"})
    assert type(loss.value_estimator) is estimator and loss.value_estimator.value_network is loss.critic_network
    batch = TestA2CContract().make_batch()
    out = run(loss, batch)
    assert torch.isfinite(total_loss(out))
    expected = batch.clone()
    estimator(value_network=loss.critic_network, **hyperparams)(expected)  # run standalone: the same advantage
    torch.testing.assert_close(run(loss, expected.select(*batch.keys(True, True), "advantage", "value_target")), out)


def _categorical_batch(seed=0):
    from tensordict import TensorDict

    from tests.objectives.models import N_ACTIONS

    torch.manual_seed(seed)
    obs = torch.randn(3, 5, OBS)
    return TensorDict({"observation": obs, "action": torch.randint(N_ACTIONS, (3, 5))}, [3, 5])


@pytest.mark.parametrize("isolate", [True, False])
def test_categorical_fast_policy_path_is_the_actors_get_dist(isolate):
    """A2C's categorical fast path (no tensordict round trip) gives the actor's log-probs,
    entropy and gradients bit for bit, and writes the logits where the actor would."""
    loss = A2CLoss(discrete_actor(), state_value())
    actor = loss.actor_network
    data = _categorical_batch()
    fast_td = data.clone()
    log_prob, dist = loss._policy(fast_td, isolate=isolate)
    (log_prob.sum() + dist.entropy().sum()).backward()
    fast_grads = [p.grad.clone() for p in actor.parameters()]
    for p in actor.parameters():
        p.grad = None
    slow_td = data.clone()
    source = slow_td.select("observation") if isolate else slow_td
    slow = actor.get_dist(source)
    slow_log_prob = slow.log_prob(data["action"])
    (slow_log_prob.sum() + slow.entropy().sum()).backward()
    assert type(dist) is type(slow)
    assert torch.equal(log_prob, slow_log_prob) and torch.equal(dist.entropy(), slow.entropy())
    for got, expected in zip(fast_grads, (p.grad for p in actor.parameters()), strict=True):
        assert torch.equal(got, expected)
    assert ("logits" in fast_td.keys()) == (not isolate) == ("logits" in slow_td.keys())


def test_categorical_fast_policy_path_without_the_distribution():
    """``need_dist=False`` (no entropy bonus): the same log-probs and gradients up to float
    rounding (log_softmax for the distribution's logits - logsumexp), no distribution built;
    actions that are no category indices are refused as the distribution's checks would."""
    loss = A2CLoss(discrete_actor(), state_value())
    actor = loss.actor_network
    data = _categorical_batch()
    log_prob, dist = loss._policy(data.clone(), isolate=True, need_dist=False)
    assert dist is None
    log_prob.sum().backward()
    fast_grads = [p.grad.clone() for p in actor.parameters()]
    for p in actor.parameters():
        p.grad = None
    slow_log_prob = actor.get_dist(data.select("observation")).log_prob(data["action"])
    slow_log_prob.sum().backward()
    torch.testing.assert_close(log_prob, slow_log_prob, rtol=0, atol=1e-6)
    for got, expected in zip(fast_grads, (p.grad for p in actor.parameters()), strict=True):
        torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="non-integer actions"):
        loss._policy(data.clone().set("action", data["action"].float() + 0.5), need_dist=False)
    with pytest.raises(RuntimeError, match="out of bounds"):
        loss._policy(data.clone().set("action", torch.full_like(data["action"], 100)), need_dist=False)


def test_policy_and_estimator_still_run_with_params_that_are_not_the_networks():
    """Skipping the functional swap (params_installed) only when the parameters are the network's."""
    from pg_modules.utils import params_installed

    loss = A2CLoss(discrete_actor(), state_value())
    own = loss.actor_network_params
    assert params_installed(loss.actor_network, own)
    assert not params_installed(loss.actor_network, own.detach())
    zeros = own.detach().clone().zero_()
    assert not params_installed(loss.actor_network, zeros)
    data = _categorical_batch()
    log_prob, _ = loss._policy(data.clone(), isolate=True, params=zeros)
    torch.testing.assert_close(log_prob, torch.full_like(log_prob, -torch.log(torch.tensor(3.0)).item()))
    # the critic's own parameters go to the (non-differentiable) estimator undetached: no gradient leaks
    data = _categorical_batch()
    from tensordict import TensorDict

    data["next"] = TensorDict(
        {
            "observation": torch.randn(3, 5, OBS),
            "reward": torch.ones(3, 5, 1),
            "done": torch.zeros(3, 5, 1, dtype=torch.bool),
            "terminated": torch.zeros(3, 5, 1, dtype=torch.bool),
        },
        [3, 5],
    )
    out = loss(data)
    out["loss_objective"].backward()
    assert all(p.grad is None or not p.grad.any() for p in loss.critic_network_params.values(True, True))


@pytest.mark.parametrize("functional", [True, False])
def test_one_critic_pass_when_the_loss_computes_its_own_advantage(functional):
    """Without an advantage in the input, the critic runs once, over the states and next states
    stacked, and that pass gives both the estimator's values and the critic loss's ``V(s)``: the
    losses and every gradient are those of TorchRL's A2CLoss, which runs it twice (no gradient,
    then with). ``clip_value`` keeps the two passes (it clips around the input's own values)."""
    import copy

    import torchrl.objectives as torchrl_objectives

    from tests.objectives.models import transitions, with_actions

    torch.manual_seed(0)
    actor, critic = discrete_actor(), state_value()
    ours = A2CLoss(actor, critic, functional=functional, entropy_coeff=0.01, loss_critic_type="l2")
    theirs = torchrl_objectives.A2CLoss(
        copy.deepcopy(actor), copy.deepcopy(critic), functional=functional, entropy_coeff=0.01, loss_critic_type="l2"
    )
    for loss in (ours, theirs):
        loss.make_value_estimator(gamma=0.9, lmbda=0.8)
    batch = with_actions(transitions(), actor)
    assert batch["next", "done"].any() and not batch["next", "done"].all()
    calls = []
    critic.module.register_forward_hook(lambda module, args, output: calls.append(tuple(args[0].shape)))
    out = ours(batch)
    assert calls == [(2, *batch.shape, OBS)]  # one pass, states and next states stacked
    expected = theirs(batch)
    for key in ("loss_objective", "loss_critic", "loss_entropy"):
        torch.testing.assert_close(out[key], expected[key])
    total_loss(out).backward()
    total_loss(expected).backward()
    for mine, reference in zip(ours.parameters(), theirs.parameters(), strict=True):
        assert mine.grad is not None and mine.grad.abs().sum() > 0
        torch.testing.assert_close(mine.grad, reference.grad)
    assert "state_value" not in batch.keys()  # the input is left as it was
    calls.clear()
    A2CLoss(actor, critic, functional=functional, clip_value=0.2)(batch.clone().set("state_value", torch.zeros(*batch.shape, 1)))
    assert calls == [(2, *batch.shape, OBS), batch.shape + (OBS,)]  # the estimator's pass, then the critic loss's

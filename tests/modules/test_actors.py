import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Binary, Bounded, Categorical, MultiOneHot, OneHot, Unbounded
from torchrl.envs import ExplorationType, GymEnv, set_exploration_type
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator

from pg_modules.modules import (
    BernoulliAction,
    ClippedNormal,
    OneHotCategoricalAction,
    atari_cnn,
    bernoulli_actor,
    categorical_actor,
    gaussian_actor,
    karpathy_net,
    tanh_normal_actor,
    unbatch_action_spec,
    value_critic,
)

RANDOM = ExplorationType.RANDOM
DETERMINISTIC = ExplorationType.DETERMINISTIC


def obs(*shape):
    return TensorDict({"observation": torch.randn(*shape)}, list(shape[:-1]))


def zero_linear(i, o):
    """An untrained policy that is exactly uniform."""
    linear = nn.Linear(i, o)
    nn.init.zeros_(linear.weight)
    nn.init.zeros_(linear.bias)
    return linear


def test_categorical_samples_indices_and_mode():
    net = nn.Linear(4, 3)
    actor = categorical_actor(net, Categorical(3))
    with set_exploration_type(RANDOM):
        td = actor(obs(5, 7, 4))
    assert td["action"].shape == (5, 7) and td["action"].dtype == torch.int64
    assert td["action_log_prob"].shape == (5, 7)
    with set_exploration_type(DETERMINISTIC):
        greedy = actor(obs(5, 4))
    torch.testing.assert_close(greedy["action"], greedy["logits"].argmax(-1))


def test_bernoulli_is_one_sigmoid_over_two_actions():
    net = nn.Linear(4, 1)
    actor = bernoulli_actor(net, Categorical(2))
    with set_exploration_type(RANDOM):
        td = actor(obs(1000, 4))
    assert td["action"].shape == (1000,) and set(td["action"].unique().tolist()) == {0, 1}
    p_up = torch.sigmoid(td["logits"].squeeze(-1))
    expected_logp = torch.where(td["action"] == 1, p_up.log(), (1 - p_up).log())
    torch.testing.assert_close(td["action_log_prob"], expected_logp)
    with set_exploration_type(DETERMINISTIC):
        greedy = actor(obs(50, 4))
    torch.testing.assert_close(greedy["action"], (greedy["logits"].squeeze(-1) > 0).long())


def test_bernoulli_action_frequency_follows_sigmoid():
    dist = BernoulliAction(logits=torch.full((20000, 1), 1.0))
    assert abs(dist.sample().float().mean() - torch.sigmoid(torch.tensor(1.0))) < 0.02


@pytest.mark.parametrize("sigma", ["fixed", "learned", "state_dependent"])
def test_gaussian_sigma_modes(sigma):
    out = 4 if sigma == "state_dependent" else 2
    actor = gaussian_actor(nn.Linear(3, out), Bounded(-1, 1, (2,)), sigma=sigma, init_sigma=0.3)
    with set_exploration_type(RANDOM):
        td = actor(obs(6, 3))
    assert td["action"].shape == (6, 2) and td["action_log_prob"].shape == (6,)
    if sigma != "state_dependent":
        torch.testing.assert_close(td["scale"], torch.full((6, 2), 0.3))
    learnable = {n for n, p in actor.named_parameters()}
    assert any("log_sigma" in n for n in learnable) == (sigma == "learned")
    with set_exploration_type(DETERMINISTIC):
        td = actor(obs(6, 3) * 10)
    torch.testing.assert_close(td["action"], td["loc"].clamp(-1, 1))
    assert (td["loc"].abs() > 1).any()  # the clipping above was exercised


def test_tanh_normal_respects_bounds():
    actor = tanh_normal_actor(nn.Linear(3, 4), Bounded(-2.0, 2.0, (2,)))
    with set_exploration_type(RANDOM):
        actions = actor(obs(500, 3))["action"]
    assert actions.abs().max() <= 2.0 and actions.abs().max() > 0.5


def test_networks_shapes_and_critic():
    assert sum(p.numel() for p in karpathy_net().parameters()) == 80 * 80 * 200 + 200 + 200 + 1
    frames = torch.zeros(2, 3, 1, 80, 80)
    assert karpathy_net(1)(frames).shape == (2, 3, 1)
    assert atari_cnn(2)(frames).shape == (2, 3, 2)
    critic = value_critic(nn.Linear(4, 1))
    assert critic(obs(2, 5, 4))["state_value"].shape == (2, 5, 1)


# ----------------------------------------------------------------------------- exploration
def _torchrl_default_interaction_type():
    actor = ProbabilisticActor(
        TensorDictModule(nn.Linear(4, 2), ["observation"], ["logits"]),
        in_keys=["logits"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
    )
    return actor.module[-1].default_interaction_type


@pytest.mark.parametrize(
    "make",
    [
        lambda: categorical_actor(nn.Linear(4, 3), Categorical(3)),
        lambda: categorical_actor(nn.Linear(4, 3), OneHot(3)),
        lambda: bernoulli_actor(nn.Linear(4, 1), Categorical(2)),
        lambda: gaussian_actor(nn.Linear(4, 2), Bounded(-1, 1, (2,))),
        lambda: gaussian_actor(nn.Linear(4, 2), Unbounded((2,))),
        lambda: tanh_normal_actor(nn.Linear(4, 4), Bounded(-1, 1, (2,))),
    ],
)
def test_outside_set_exploration_type_actors_act_like_torchrl(make):
    """TorchRL's ProbabilisticActor is deterministic by default; collectors set RANDOM themselves."""
    actor = make()
    assert actor.module[-1].default_interaction_type == _torchrl_default_interaction_type()
    batch = obs(200, 4)
    first, second = actor(batch.clone())["action"], actor(batch.clone())["action"]
    torch.testing.assert_close(first, second)
    with set_exploration_type(DETERMINISTIC):
        torch.testing.assert_close(actor(batch.clone())["action"], first)
    with set_exploration_type(RANDOM):
        sampled = actor(batch.clone())["action"]
    assert not torch.equal(sampled, first)


def test_collector_samples_our_actor():
    from torchrl.collectors import Collector

    env = GymEnv("CartPole-v1")
    actor = categorical_actor(zero_linear(4, 2), env.action_spec)  # tied logits: the greedy action is always 0
    collector = Collector(env, actor, frames_per_batch=64, total_frames=64)
    batch = next(iter(collector))
    collector.shutdown()
    actions = batch["action"].argmax(-1)
    assert 0 < actions.float().mean() < 1


# ----------------------------------------------------------------------------- one-hot
def test_categorical_one_hot_spec_samples_one_hot_actions():
    spec = OneHot(3)  # bool actions, unlike GymEnv's int64 ones
    actor = categorical_actor(nn.Linear(4, 3), spec)
    assert actor.spec["action"] == spec
    with set_exploration_type(RANDOM):
        td = actor(obs(2000, 4))
    action = td["action"]
    assert action.shape == (2000, 3) and spec.is_in(action) and (action.sum(-1) == 1).all()
    index = action.long().argmax(-1, keepdim=True)
    assert set(index.unique().tolist()) == {0, 1, 2}
    logp = torch.log_softmax(td["logits"], -1).gather(-1, index).squeeze(-1)
    torch.testing.assert_close(td["action_log_prob"], logp)
    torch.testing.assert_close(actor.get_dist(td).log_prob(action), logp)
    with set_exploration_type(DETERMINISTIC):
        greedy = actor(obs(50, 4))
    assert spec.is_in(greedy["action"])
    torch.testing.assert_close(greedy["action"].long(), nn.functional.one_hot(greedy["logits"].argmax(-1), 3))


@pytest.mark.parametrize("make, out", [(categorical_actor, 2), (bernoulli_actor, 1)])
def test_deterministic_one_hot_action_is_valid_with_tied_logits(make, out):
    actor = make(zero_linear(4, out), OneHot(2))
    with set_exploration_type(DETERMINISTIC):
        action = actor(obs(5, 4))["action"]
    assert (action.sum(-1) == 1).all()


def test_one_hot_mode_breaks_ties_like_categorical():
    logits = torch.tensor([[0.0, 0.0, -1.0], [-1.0, 2.0, 2.0]])
    mode = OneHotCategoricalAction(logits=logits).mode
    assert mode.tolist() == [[1, 0, 0], [0, 1, 0]]
    assert torch.equal(mode.argmax(-1), torch.distributions.Categorical(logits=logits).mode)


def test_bernoulli_one_hot_spec():
    spec = OneHot(2, dtype=torch.int64)
    actor = bernoulli_actor(nn.Linear(4, 1), spec)
    with set_exploration_type(RANDOM):
        td = actor(obs(1000, 4))
    action = td["action"]
    assert action.shape == (1000, 2) and spec.is_in(action)
    p_up = torch.sigmoid(td["logits"].squeeze(-1))
    torch.testing.assert_close(td["action_log_prob"], torch.where(action[:, 1] == 1, p_up.log(), (1 - p_up).log()))
    with set_exploration_type(DETERMINISTIC):
        greedy = actor(obs(50, 4))
    torch.testing.assert_close(greedy["action"], nn.functional.one_hot((greedy["logits"].squeeze(-1) > 0).long(), 2))


@pytest.mark.parametrize("make, out", [(categorical_actor, 2), (bernoulli_actor, 1)])
def test_random_policy_on_one_hot_gym_cartpole(make, out):
    """GymEnv's CartPole takes one-hot actions: index actions gave ~9-step episodes (always pushing left)."""
    env = GymEnv("CartPole-v1")
    assert isinstance(env.action_spec, OneHot)
    env.set_seed(0)
    actor = make(zero_linear(4, out), env.action_spec)
    with set_exploration_type(RANDOM):
        rollout = env.rollout(1000, actor, break_when_any_done=False)
    assert env.action_spec.is_in(rollout["action"])
    mean_length = 1000 / rollout["next", "done"].sum().item()
    assert 15 < mean_length < 35  # a uniform random policy: about 22
    with set_exploration_type(DETERMINISTIC):
        greedy = env.rollout(30, actor, break_when_any_done=False)["action"]
    assert env.action_spec.is_in(greedy) and (greedy.sum(-1) == 1).all()


@pytest.mark.parametrize(
    "make, spec",
    [
        (categorical_actor, MultiOneHot([2, 3])),
        (categorical_actor, Binary(3)),
        (categorical_actor, Bounded(-1, 1, (2,))),
        (bernoulli_actor, Unbounded((1,))),
        (gaussian_actor, Categorical(3)),
        (gaussian_actor, OneHot(3)),
        (tanh_normal_actor, Unbounded((2,))),
    ],
)
def test_unsupported_specs_are_refused_in_one_line(make, spec):
    with pytest.raises(ValueError) as err:
        make(nn.Linear(4, 2), spec)
    assert "\n" not in str(err.value)


def test_bernoulli_needs_exactly_two_actions():
    with pytest.raises(ValueError, match="two actions"):
        bernoulli_actor(nn.Linear(4, 1), OneHot(3))


# ----------------------------------------------------------------------------- batched specs
@pytest.mark.parametrize(
    "spec, batch, event",
    [
        (Categorical(3, shape=(8,)), (8,), ()),
        (OneHot(3, shape=(8, 3)), (8,), (3,)),
        (Bounded(-1, 1, (8, 2)), (8,), (2,)),
        (Unbounded((4, 8, 2)), (4, 8), (2,)),
        (Categorical(3), (), ()),
        (Bounded(-1, 1, (2,)), (), (2,)),
    ],
)
def test_unbatch_action_spec(spec, batch, event):
    batch_shape, single = unbatch_action_spec(spec)
    assert tuple(batch_shape) == batch and tuple(single.shape) == event and type(single) is type(spec)


def test_unbatch_refuses_different_bounds_across_envs():
    spec = Bounded(torch.tensor([[-1.0], [-2.0]]), torch.tensor([[1.0], [2.0]]), (2, 1))
    with pytest.raises(ValueError, match="different bounds"):
        unbatch_action_spec(spec)


@pytest.mark.parametrize(
    "make, out, batched, single",
    [
        (categorical_actor, 3, Categorical(3, shape=(8,)), Categorical(3)),
        (categorical_actor, 3, OneHot(3, shape=(8, 3)), OneHot(3)),
        (bernoulli_actor, 1, Categorical(2, shape=(8,)), Categorical(2)),
        (lambda n, s: gaussian_actor(n, s, sigma="fixed", init_sigma=3.0), 1, Bounded(-2, 2, (8, 1)), Bounded(-2, 2, (1,))),
        (tanh_normal_actor, 2, Bounded(-2, 2, (8, 1)), Bounded(-2, 2, (1,))),
    ],
)
def test_batched_action_spec_works_like_unbatched(make, out, batched, single):
    """[8, T] collected data through an actor built from an 8-env spec, as from one env's spec."""
    net = nn.Linear(4, out)
    actor_b, actor_1 = make(net, batched), make(net, single)
    assert actor_b.spec["action"] == single
    data = obs(8, 5, 4)
    for mode in (RANDOM, DETERMINISTIC):
        with set_exploration_type(mode):
            torch.manual_seed(0)
            td_b = actor_b(data.clone())
            torch.manual_seed(0)
            td_1 = actor_1(data.clone())
        torch.testing.assert_close(td_b["action"], td_1["action"])
        torch.testing.assert_close(td_b["action_log_prob"], td_1["action_log_prob"])
        assert single.is_in(td_b["action"])


# ----------------------------------------------------------------------------- keys
def _torchrl_default_log_prob_key():
    actor = ProbabilisticActor(
        TensorDictModule(nn.Linear(4, 2), ["observation"], ["logits"]),
        in_keys=["logits"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
    )
    return actor.log_prob_key


HEAD_CASES = [
    (categorical_actor, 3, Categorical(3)),
    (categorical_actor, 3, OneHot(3)),
    (bernoulli_actor, 1, Categorical(2)),
    (gaussian_actor, 2, Bounded(-1, 1, (2,))),
    (tanh_normal_actor, 4, Bounded(-1, 1, (2,))),
]


@pytest.mark.parametrize("make, out, spec", HEAD_CASES)
def test_default_log_prob_key_is_torchrl_losses_default(make, out, spec):
    from torchrl.objectives import A2CLoss, PPOLoss

    actor = make(nn.Linear(4, out), spec)
    assert actor.log_prob_key == _torchrl_default_log_prob_key() == "action_log_prob"
    critic = value_critic(nn.Linear(4, 1))
    assert PPOLoss(actor, critic).tensor_keys.sample_log_prob == actor.log_prob_key
    assert A2CLoss(actor, critic).tensor_keys.action == "action"
    with set_exploration_type(RANDOM):
        assert "action_log_prob" in actor(obs(3, 4)).keys()


@pytest.mark.parametrize("make, out, spec", HEAD_CASES)
def test_keys_are_settable(make, out, spec):
    actor = make(nn.Linear(4, out), spec, in_key="obs", action_key=("agent", "act"), log_prob_key="logp")
    assert actor.in_keys == ["obs"] and actor.log_prob_key == "logp"
    with set_exploration_type(RANDOM):
        td = actor(TensorDict({"obs": torch.randn(3, 4)}, [3]))
    assert ("agent", "act") in td.keys(True) and "logp" in td.keys()
    assert "action" not in td.keys() and "action_log_prob" not in td.keys()
    torch.testing.assert_close(actor.get_dist(td).log_prob(td["agent", "act"]), td["logp"])


# ----------------------------------------------------------------------------- gaussian bounds
def test_gaussian_keeps_every_action_inside_the_bounds():
    spec = Bounded(torch.tensor([-2.0, 0.0]), torch.tensor([2.0, 1.0]), (2,))
    net = nn.Linear(3, 2)
    with torch.no_grad():
        net.bias.copy_(torch.tensor([1.5, 0.9]))  # means near the upper bounds
    actor = gaussian_actor(net, spec, sigma="fixed", init_sigma=1.0)
    with set_exploration_type(RANDOM):
        td = actor(TensorDict({"observation": torch.zeros(100_000, 3)}, [100_000]))
    assert spec.is_in(td["action"]) and not ((td["action"] < spec.low) | (td["action"] > spec.high)).any()
    # the clipped share is the Gaussian's tail mass beyond the bound
    at_high = (td["action"] == spec.high).float().mean(0)
    expected = 1 - torch.special.ndtr((spec.high - torch.tensor([1.5, 0.9])) / 1.0)
    torch.testing.assert_close(at_high, expected, atol=0.01, rtol=0)
    # and the stored log-prob is the one a loss recomputes from the stored action
    torch.testing.assert_close(actor.get_dist(td).log_prob(td["action"]), td["action_log_prob"])


def test_unclipped_gaussian_leaves_the_bounds():
    spec = Bounded(-2.0, 2.0, (1,))  # Pendulum's torque
    actor = gaussian_actor(zero_linear(3, 1), spec, sigma="fixed", clip=False)
    assert actor.module[-1].distribution_class is IndependentNormal
    with set_exploration_type(RANDOM):
        action = actor(TensorDict({"observation": torch.zeros(100_000, 3)}, [100_000]))["action"]
    assert abs((action.abs() > 2).float().mean() - 2 * (1 - torch.special.ndtr(torch.tensor(2.0)))) < 0.005  # ~4.6%


def test_unbounded_gaussian_is_not_clipped():
    actor = gaussian_actor(nn.Linear(3, 2), Unbounded((2,)))
    assert actor.module[-1].distribution_class is IndependentNormal


def test_clipped_normal_is_a_distribution():
    """Masses at the bounds plus the density inside integrate to one."""
    loc, scale, low, high = torch.tensor([0.3]), torch.tensor([0.8]), torch.tensor(-0.5), torch.tensor(1.0)
    dist = ClippedNormal(loc, scale, low, high)
    grid = torch.linspace(-0.5, 1.0, 20001)[1:-1].unsqueeze(-1)
    inside = torch.trapezoid(dist.log_prob(grid).exp(), grid.squeeze(-1))
    ends = dist.log_prob(low.view(1)).exp() + dist.log_prob(high.view(1)).exp()
    torch.testing.assert_close(inside + ends, torch.tensor(1.0), atol=1e-4, rtol=0)
    samples = dist.sample((200_000,))
    torch.testing.assert_close(samples.mean(0), dist.mean, atol=0.01, rtol=0)
    torch.testing.assert_close(dist.entropy(), torch.distributions.Normal(loc, scale).entropy().sum(-1))
    torch.testing.assert_close(dist.mode, loc)
    assert dist.support.check(samples).all()


def test_clipped_normal_log_prob_has_finite_gradients_far_outside():
    loc = torch.tensor([50.0, -50.0, 0.0], requires_grad=True)
    dist = ClippedNormal(loc, torch.ones(3), torch.tensor(-1.0), torch.tensor(1.0))
    lp = dist.log_prob(torch.tensor([1.0, 1.0, 1.0]))  # loc[1] = -50 and yet a = high: a rare event
    lp.backward()
    assert torch.isfinite(lp) and torch.isfinite(loc.grad).all() and loc.grad[1] > 0


# ----------------------------------------------------------------- collection policy
def _lean_pair(n_actions=3, batch=(8,)):
    from pg_modules.modules.collection import CategoricalSampler, collection_policy

    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(4, 16), nn.Tanh(), nn.Linear(16, n_actions))
    actor = categorical_actor(net, Categorical(n_actions))
    sampler = collection_policy(actor)
    assert isinstance(sampler, CategoricalSampler)
    return actor, sampler


def test_categorical_sampler_draws_the_actors_actions_and_log_probs():
    """Same entries, dtypes, logits and (from the same RNG state) actions as the actor; the
    log-probabilities are the actor's distribution's up to float rounding, and exactly those the
    losses' categorical fast path recomputes (so PPO's first ratio is exactly 1)."""
    from tensordict import TensorDict
    from torchrl.envs import ExplorationType, set_exploration_type

    from pg_modules.objectives import A2CLoss

    actor, sampler = _lean_pair()
    assert sampler.in_keys == actor.in_keys and sampler.out_keys == actor.out_keys
    assert {id(p) for p in sampler.parameters()} == {id(p) for p in actor.parameters()}, "shares the actor's parameters"
    loss = A2CLoss(actor, ValueOperator(nn.Linear(4, 1), in_keys=["observation"]))
    obs = torch.randn(5, 8, 4)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        for seed in range(20):
            torch.manual_seed(seed)
            expected = actor(TensorDict({"observation": obs}, obs.shape[:-1]))
            torch.manual_seed(seed)
            got = sampler(TensorDict({"observation": obs}, obs.shape[:-1]))
            assert set(got.keys()) == set(expected.keys())
            for key in expected.keys():
                assert got[key].dtype == expected[key].dtype, key
                if key == "action_log_prob":
                    torch.testing.assert_close(got[key], expected[key], rtol=0, atol=1e-6)
                else:
                    assert torch.equal(got[key], expected[key]), key
            dist = actor.get_dist(TensorDict({"observation": obs}, obs.shape[:-1]))
            torch.testing.assert_close(dist.log_prob(got["action"]), got["action_log_prob"], rtol=0, atol=1e-6)
            recomputed, _ = loss._policy(got.clone(), isolate=True, need_dist=False)
            assert torch.equal(recomputed, got["action_log_prob"])


def test_categorical_sampler_matches_the_softmax_statistically():
    from tensordict import TensorDict
    from torchrl.envs import ExplorationType, set_exploration_type

    actor, sampler = _lean_pair(n_actions=3)
    obs = torch.randn(1, 4).expand(20000, 4)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        actions = sampler(TensorDict({"observation": obs}, [20000]))["action"]
        probs = torch.softmax(actor.module[0].module(obs[:1]), -1)[0]
    freq = torch.bincount(actions, minlength=3).float() / len(actions)
    assert (freq - probs).abs().max() < 0.02


def test_categorical_sampler_is_deterministic_outside_random_exploration():
    from tensordict import TensorDict
    from torchrl.envs import ExplorationType, set_exploration_type

    actor, sampler = _lean_pair()
    obs = torch.randn(8, 4)
    with torch.no_grad():
        for mode in (None, ExplorationType.DETERMINISTIC):
            if mode is None:
                got, expected = (m(TensorDict({"observation": obs}, [8])) for m in (sampler, actor))
            else:
                with set_exploration_type(mode):
                    got, expected = (m(TensorDict({"observation": obs}, [8])) for m in (sampler, actor))
            assert torch.equal(got["action"], expected["action"])
            assert torch.equal(got["action"], actor.module[0].module(obs).argmax(-1))


def test_collection_policy_keeps_other_actors():
    from torchrl.data import Bounded, OneHot

    from pg_modules.modules.collection import collection_policy

    for actor in (
        categorical_actor(nn.Linear(4, 2), OneHot(2)),
        bernoulli_actor(nn.Linear(4, 1), Categorical(2)),
        gaussian_actor(nn.Linear(4, 2), Bounded(-1, 1, (2,))),
    ):
        assert collection_policy(actor) is actor

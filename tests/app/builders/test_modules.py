import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from omegaconf import OmegaConf
from tensordict import TensorDict
from tensordict.nn import CompositeDistribution, set_composite_lp_aggregate
from torch import nn
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import CatTensors, ExplorationType, GymEnv, GymWrapper, SerialEnv, TransformedEnv, set_exploration_type
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator

from pg_modules.app.builders.modules import build_actor, build_actor_critic, build_critic
from pg_modules.modules import ClippedNormal
from pg_modules.objectives import A2CLoss

RANDOM = ExplorationType.RANDOM
DETERMINISTIC = ExplorationType.DETERMINISTIC


def mlp_cfg(hidden=(8,), **extra):
    return OmegaConf.create({"name": "mlp", "hidden": list(hidden), "activation": "tanh", **extra})


def head(name, **extra):
    return OmegaConf.create({"name": name, **extra})


def data(*shape, action=None):
    td = TensorDict({"observation": torch.randn(*shape)}, list(shape[:-1]))
    if action is not None:
        td.set("action", action)
    return td


def test_bernoulli_needs_exactly_two_actions():
    with pytest.raises(ValueError, match="two actions"):
        build_actor(mlp_cfg(), head("bernoulli"), Unbounded((4,)), Categorical(3))


def test_mlp_flattens_frames():
    actor = build_actor(mlp_cfg(), head("bernoulli"), Unbounded((1, 80, 80)), Categorical(2))
    frames = TensorDict({"observation": torch.rand(3, 1, 80, 80)}, [3])
    assert actor(frames)["action"].shape == (3,)


# ----------------------------------------------------------------------------- batched specs
BATCHED_CASES = [
    ("categorical", Unbounded((8, 4)), Categorical(2, shape=(8,)), Unbounded((4,)), Categorical(2)),
    ("categorical", Unbounded((8, 4)), OneHot(2, shape=(8, 2)), Unbounded((4,)), OneHot(2)),
    ("bernoulli", Unbounded((8, 1, 80, 80)), Categorical(2, shape=(8,)), Unbounded((1, 80, 80)), Categorical(2)),
    ("gaussian", Unbounded((8, 3)), Bounded(-2, 2, (8, 1)), Unbounded((3,)), Bounded(-2, 2, (1,))),
    ("tanh_normal", Unbounded((8, 3)), Bounded(-2, 2, (8, 1)), Unbounded((3,)), Bounded(-2, 2, (1,))),
]


@pytest.mark.parametrize("name, obs_b, act_b, obs_1, act_1", BATCHED_CASES)
def test_build_actor_with_batched_specs_is_the_unbatched_actor(name, obs_b, act_b, obs_1, act_1):
    cfg = head(name, sigma="learned", init_sigma=1.0)
    torch.manual_seed(0)
    batched = build_actor(mlp_cfg(), cfg, obs_b, act_b)
    torch.manual_seed(0)
    single = build_actor(mlp_cfg(), cfg, obs_1, act_1)
    assert batched.spec["action"] == act_1
    for (n, p), (_, q) in zip(batched.named_parameters(), single.named_parameters(), strict=True):
        assert p.shape == q.shape and torch.equal(p, q), n
    rollout = TensorDict({"observation": torch.randn(8, 5, *obs_1.shape)}, [8, 5])  # collected [envs, time] data
    with set_exploration_type(DETERMINISTIC):
        torch.testing.assert_close(batched(rollout.clone())["action"], single(rollout.clone())["action"])
    with set_exploration_type(RANDOM):
        assert act_1.is_in(batched(rollout.clone())["action"])


def test_build_with_a_batched_torchrl_env():
    env = SerialEnv(2, lambda: GymEnv("CartPole-v1"))
    assert env.action_spec.shape == (2, 2) and env.observation_spec["observation"].shape == (2, 4)
    actor = build_actor(mlp_cfg(), head("categorical"), env.observation_spec["observation"], env.action_spec)
    critic = build_critic(mlp_cfg(), env.observation_spec)  # a Composite carries the batch shape
    qvalue = build_critic(mlp_cfg(), env.observation_spec["observation"], kind="action_value", action_spec=env.action_spec)
    with set_exploration_type(RANDOM):
        rollout = env.rollout(6, actor, break_when_any_done=False)
    env.close()
    assert env.action_spec_unbatched.is_in(rollout["action"])
    assert critic(rollout)["state_value"].shape == (2, 6, 1)
    assert qvalue(rollout)["action_value"].shape == (2, 6, 2)


def test_mismatched_batch_shapes_are_refused():
    with pytest.raises(ValueError, match="batched"):
        build_actor(mlp_cfg(), head("categorical"), Unbounded((4,)), Categorical(2, shape=(8,)))


# ----------------------------------------------------------------------------- keys and head config
def test_build_actor_keys():
    actor = build_actor(
        mlp_cfg(), head("categorical"), Unbounded((4,)), Categorical(3), in_key="obs", action_key="act", log_prob_key="logp"
    )
    with set_exploration_type(RANDOM):
        td = actor(TensorDict({"obs": torch.randn(5, 4)}, [5]))
    assert {"act", "logp"} <= set(td.keys()) and actor.log_prob_key == "logp"


def test_default_keys():
    actor = build_actor(mlp_cfg(), head("categorical"), Unbounded((4,)), Categorical(3))
    assert actor.in_keys == ["observation"] and actor.out_keys[-2:] == ["action", "action_log_prob"]


def test_gaussian_head_config_defaults_and_clip():
    old = build_actor(mlp_cfg(), head("gaussian"), Unbounded((3,)), Bounded(-1, 1, (2,)))  # no sigma/init_sigma/clip keys
    assert old.module[-1].distribution_class is ClippedNormal
    assert any("log_sigma" in n for n, _ in old.named_parameters())
    torch.testing.assert_close(old(data(4, 3))["scale"], torch.ones(4, 2))
    unclipped_head = head("gaussian", clip=False, sigma="fixed", init_sigma=0.5)
    unclipped = build_actor(mlp_cfg(), unclipped_head, Unbounded((3,)), Bounded(-1, 1, (2,)))
    assert unclipped.module[-1].distribution_class is IndependentNormal
    torch.testing.assert_close(unclipped(data(4, 3))["scale"], torch.full((4, 2), 0.5))


def test_unknown_head_is_refused():
    with pytest.raises(ValueError, match="head.name"):
        build_actor(mlp_cfg(), head("beta"), Unbounded((3,)), Bounded(-1, 1, (2,)))


# ----------------------------------------------------------------------------- critics
def test_build_critic_kinds():
    obs = Unbounded((4,))
    v = build_critic(mlp_cfg(), obs)
    assert isinstance(v, ValueOperator) and v(data(2, 5, 4))["state_value"].shape == (2, 5, 1)
    q = build_critic(mlp_cfg(), obs, kind="action_value", action_spec=Categorical(3))
    assert q(data(2, 5, 4))["action_value"].shape == (2, 5, 3)
    q = build_critic(mlp_cfg(), Unbounded((2, 4)), kind="action_value", action_spec=OneHot(3, shape=(2, 3)))
    assert q(data(2, 5, 4))["action_value"].shape == (2, 5, 3)
    qsa = build_critic(mlp_cfg(), obs, kind="state_action_value", action_spec=Bounded(-1, 1, (2,)))
    assert qsa.in_keys == ["observation", "action"]
    assert qsa(data(2, 5, 4, action=torch.rand(2, 5, 2)))["state_action_value"].shape == (2, 5, 1)


def test_build_critic_keys():
    q = build_critic(
        mlp_cfg(),
        Unbounded((4,)),
        kind="state_action_value",
        action_spec=Bounded(-1, 1, (2,)),
        in_key="obs",
        action_key="act",
        out_key="q",
    )
    assert q.in_keys == ["obs", "act"] and q.out_keys == ["q"]
    v = build_critic(mlp_cfg(), Unbounded((4,)), in_key="obs", out_key=("critic", "v"))
    assert v(TensorDict({"obs": torch.zeros(3, 4)}, [3]))["critic", "v"].shape == (3, 1)


def test_build_critic_batched_specs():
    v = build_critic(mlp_cfg(), Unbounded((8, 4)), action_spec=Categorical(2, shape=(8,)))
    assert v.module[0].in_features == 4
    v = build_critic(mlp_cfg(), Composite(observation=Unbounded((8, 4)), shape=(8,)))
    assert v.module[0].in_features == 4
    q = build_critic(mlp_cfg(), Unbounded((8, 3)), kind="state_action_value", action_spec=Bounded(-1, 1, (8, 2)))
    assert q.module.module[0].in_features == 3 + 2


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"kind": "advantage"}, "kind"),
        ({"kind": "action_value"}, "action_spec"),
        ({"kind": "action_value", "action_spec": Bounded(-1, 1, (2,))}, "discrete"),
        ({"kind": "state_action_value", "action_spec": Categorical(3)}, "action_value"),
    ],
)
def test_build_critic_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        build_critic(mlp_cfg(), Unbounded((4,)), **kwargs)


def test_state_action_critic_needs_vector_observations():
    with pytest.raises(ValueError, match="vector observations"):
        build_critic(mlp_cfg(), Unbounded((1, 80, 80)), kind="state_action_value", action_spec=Bounded(-1, 1, (2,)))


# ----------------------------------------------------------------------------- actor-critic
def _trunk_params(module):
    return {p.data_ptr() for p in module.module[0].parameters()}


def test_actor_critic_without_shared_trunk_has_two_networks():
    for cfg in (mlp_cfg(), mlp_cfg(shared_trunk=False)):
        actor, critic = build_actor_critic(cfg, head("categorical"), Unbounded((4,)), Categorical(2))
        assert isinstance(actor, ProbabilisticActor) and isinstance(critic, ValueOperator)
        assert not {p.data_ptr() for p in actor.parameters()} & {p.data_ptr() for p in critic.parameters()}


def test_shared_trunk_is_one_module():
    actor, critic = build_actor_critic(mlp_cfg((16, 8), shared_trunk=True), head("categorical"), Unbounded((4,)), Categorical(3))
    trunk = actor.module[0]
    assert trunk is critic.module[0] and _trunk_params(actor) == _trunk_params(critic)
    # mlp: the trunk is the hidden layers, each head one Linear
    assert [type(m) for m in trunk.module] == [nn.Linear, nn.Tanh, nn.Linear, nn.Tanh]
    x = data(5, 4)
    with set_exploration_type(DETERMINISTIC):
        td = actor(x.clone())
    hidden = trunk.module(x["observation"])
    torch.testing.assert_close(td["hidden"], hidden)
    torch.testing.assert_close(td["logits"], actor.module[1].module(hidden))
    value = critic(x.clone())["state_value"]
    assert value.shape == (5, 1) and isinstance(critic.module[1].module, nn.Linear)
    torch.testing.assert_close(value, critic.module[1].module(hidden))
    n_params = sum(p.numel() for p in {p.data_ptr(): p for m in (actor, critic) for p in m.parameters()}.values())
    assert n_params == (4 * 16 + 16) + (16 * 8 + 8) + (8 * 3 + 3) + (8 + 1)


@pytest.mark.parametrize("separate_losses", [True, False])
def test_separate_losses_keeps_the_critic_gradient_out_of_the_trunk(separate_losses):
    from torchrl.objectives import A2CLoss

    actor, critic = build_actor_critic(mlp_cfg((16,), shared_trunk=True), head("categorical"), Unbounded((4,)), Categorical(2))
    batch = data(10, 4)
    with set_exploration_type(RANDOM):
        actor(batch)
    batch.update({"advantage": torch.randn(10, 1), "value_target": torch.randn(10, 1)})
    loss = A2CLoss(actor, critic, separate_losses=separate_losses)
    loss(batch.clone())["loss_critic"].backward()
    trunk_grads = [p.grad for n, p in loss.named_parameters() if n.startswith("actor_network_params.module.0")]
    assert trunk_grads
    reaches_trunk = any(g is not None and g.abs().sum() > 0 for g in trunk_grads)
    assert reaches_trunk == (not separate_losses)
    critic_head = [p.grad for n, p in loss.named_parameters() if n.startswith("critic_network_params")]
    assert critic_head and all(g is not None and g.abs().sum() > 0 for g in critic_head)


@pytest.mark.parametrize(
    "network",
    [
        {"name": "karpathy", "hidden": 16},
        {"name": "atari_cnn", "hidden": 16},
        {"name": "mlp", "hidden": [16], "activation": "relu"},
    ],
)
def test_shared_trunk_on_frames(network):
    cfg = OmegaConf.create({**network, "shared_trunk": True})
    actor, critic = build_actor_critic(cfg, head("bernoulli"), Unbounded((1, 80, 80)), Categorical(2))
    frames = TensorDict({"observation": torch.rand(2, 3, 1, 80, 80)}, [2, 3])
    with set_exploration_type(RANDOM):
        assert actor(frames.clone())["action"].shape == (2, 3)
    assert critic(frames.clone())["state_value"].shape == (2, 3, 1)
    assert actor.module[0] is critic.module[0]


def test_shared_trunk_q_critics():
    cfg = mlp_cfg((16,), shared_trunk=True)
    _, q = build_actor_critic(cfg, head("categorical"), Unbounded((4,)), OneHot(3), critic_kind="action_value")
    assert q(data(5, 4))["action_value"].shape == (5, 3)
    _, qsa = build_actor_critic(
        cfg, head("gaussian"), Unbounded((4,)), Bounded(-1, 1, (2,)), critic_kind="state_action_value", critic_out_key="q"
    )
    assert qsa.in_keys == ["observation", "action"]
    td = qsa(data(5, 4, action=torch.rand(5, 2)))
    assert td["q"].shape == (5, 1) and qsa.module[1].module.module.in_features == 16 + 2


def test_shared_trunk_keys_and_batched_specs():
    actor, critic = build_actor_critic(
        mlp_cfg((16,), shared_trunk=True),
        head("tanh_normal"),
        Unbounded((8, 3)),
        Bounded(-2, 2, (8, 1)),
        in_key="obs",
        action_key="act",
        log_prob_key="logp",
        hidden_key="features",
        critic_out_key="v",
    )
    td = TensorDict({"obs": torch.randn(8, 5, 3)}, [8, 5])
    with set_exploration_type(RANDOM):
        actor(td)
    assert {"features", "act", "logp"} <= set(td.keys()) and td["act"].abs().max() <= 2
    assert critic(td)["v"].shape == (8, 5, 1)


def test_shared_trunk_needs_a_hidden_layer():
    with pytest.raises(ValueError, match="hidden layer"):
        build_actor_critic(mlp_cfg((), shared_trunk=True), head("categorical"), Unbounded((4,)), Categorical(2))


def test_shared_trunk_policy_steps_a_gym_env():
    env = GymEnv("CartPole-v1")
    cfg = mlp_cfg((16,), shared_trunk=True)
    actor, _ = build_actor_critic(cfg, head("categorical"), env.observation_spec["observation"], env.action_spec)
    with set_exploration_type(RANDOM):
        rollout = env.rollout(20, actor, break_when_any_done=False)
    assert env.action_spec.is_in(rollout["action"]) and "action_log_prob" in rollout.keys()


@pytest.mark.parametrize(
    "name, spec, match",
    [
        ("beta", Categorical(2), "head.name"),
        ("categorical", Bounded(-1, 1, (2,)), "Categorical or OneHot"),
        ("gaussian", Categorical(2), "Bounded"),
    ],
)
def test_head_and_spec_mismatch_is_one_line(name, spec, match):
    with pytest.raises(ValueError, match=match) as err:
        build_actor(mlp_cfg(), head(name), Unbounded((4,)), spec)
    assert "\n" not in str(err.value)


class _SpacesEnv(gym.Env):
    """A gymnasium env with the action and observation space asked for: a Dict of a Box and a
    Discrete, a Box of shape (2, 2), a MultiDiscrete; a Dict or a Box observation. Reward: the
    "grip" choice 2 and a "move" near (0.5, -0.5) pay, so a policy's parts matter."""

    ACTIONS = {
        "dict": lambda: spaces.Dict(move=spaces.Box(-1, 1, (2,), np.float32), grip=spaces.Discrete(3)),
        "box22": lambda: spaces.Box(-1, 1, (2, 2), np.float32),
        "multidiscrete": lambda: spaces.MultiDiscrete([3, 2]),
    }

    def __init__(self, action="dict", observation="box"):
        self.action_space = self.ACTIONS[action]()
        box = spaces.Box(-5, 5, (3,), np.float32)
        self.observation_space = spaces.Dict(pos=box, vel=spaces.Box(-5, 5, (2,), np.float32)) if observation == "dict" else box
        self.steps = 0

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.steps = 0
        return self.observation_space.sample(), {}

    def step(self, action):
        self.steps += 1
        reward = 0.0
        if isinstance(action, dict):
            reward = float(action["grip"] == 2) - float(np.abs(action["move"] - [0.5, -0.5]).sum())
        return self.observation_space.sample(), reward, False, self.steps >= 8, {}


def _spaces_env(action="dict", observation="box"):
    return GymWrapper(_SpacesEnv(action, observation), categorical_action_encoding=True)


@pytest.mark.parametrize("shared_trunk", [False, True])
@pytest.mark.parametrize("head_name", ["gaussian", "tanh_normal", "categorical"])
def test_a_dict_action_space_gets_one_head_per_part(head_name, shared_trunk):
    env = _spaces_env("dict")
    actor, critic = build_actor_critic(
        mlp_cfg((16,), shared_trunk=shared_trunk), head(head_name), env.observation_spec, env.full_action_spec
    )
    with set_exploration_type(RANDOM), torch.no_grad():
        rollout = env.rollout(8, actor)
    assert env.full_action_spec.is_in(rollout.select("move", "grip"))
    assert rollout["grip"].shape == (8,) and rollout["move"].shape == (8, 2)
    dist = actor.get_dist(rollout)
    assert isinstance(dist, CompositeDistribution) and set(dist.dists) == {"move", "grip"}
    assert type(dist.dists["grip"]) is torch.distributions.Categorical  # the discrete part: categorical whatever head.name
    with set_composite_lp_aggregate(False):
        stored = actor.log_prob(rollout)  # the collector's log-probabilities are the loss's
    torch.testing.assert_close(stored["grip_log_prob"], rollout["grip_log_prob"])
    torch.testing.assert_close(stored["move_log_prob"], rollout["move_log_prob"])
    loss = A2CLoss(actor, critic)
    assert sorted(loss.tensor_keys.action) == ["grip", "move"]
    out = loss(rollout)
    (out["loss_objective"] + out["loss_entropy"]).backward()
    trunk = actor.module[0].module
    output_layer = [m for m in trunk.modules() if isinstance(m, nn.Linear)][-1]
    sizes = {"move": 2, "grip": 3}
    move_rows = output_layer.weight.grad[: sizes["move"]]
    grip_rows = output_layer.weight.grad[sizes["move"] : sizes["move"] + sizes["grip"]]
    assert move_rows.abs().sum() > 0 and grip_rows.abs().sum() > 0, "each part's outputs learn"


@pytest.mark.parametrize(
    "action, observation, match",
    [
        ("box22", "box", r"action 'action': a BoundedContinuous action of shape \(2, 2\) is not supported"),
        ("multidiscrete", "box", r"a MultiDiscrete action space \(MultiCategorical, nvec \[3, 2\]\)"),
        ("dict", "dict", r"no 'observation' entry but \['pos', 'vel'\] \(a gymnasium Dict observation space\).*CatTensors"),
    ],
)
def test_spaces_no_head_acts_in_are_refused_in_one_line(action, observation, match):
    env = _spaces_env(action, observation)
    with pytest.raises(ValueError, match=match) as err:
        build_actor_critic(mlp_cfg(), head("gaussian"), env.observation_spec, env.full_action_spec)
    assert "\n" not in str(err.value)


def test_a_dict_observation_concatenated_with_torchrl_cat_tensors_builds():
    env = TransformedEnv(_spaces_env("dict", "dict"), CatTensors(["pos", "vel"], "observation"))
    actor, _ = build_actor_critic(mlp_cfg(), head("gaussian"), env.observation_spec, env.full_action_spec)
    with torch.no_grad():
        assert env.rollout(3, actor)["move"].shape == (3, 2)


def _linears(module):
    return [m for m in module.modules() if isinstance(m, nn.Linear)]


def _orthogonal_with_gain(layer, gain) -> bool:
    weight = layer.weight.detach()
    rows, cols = weight.shape
    gram = weight @ weight.T if rows <= cols else weight.T @ weight
    return torch.allclose(gram, gain**2 * torch.eye(min(rows, cols)), atol=1e-5) and not layer.bias.detach().any()


@pytest.mark.parametrize("shared_trunk", [False, True])
def test_mlp_orthogonal_init_is_sb3s(shared_trunk):
    # SB3's ortho_init (CleanRL's layer_init): sqrt 2 on the hidden layers, 0.01 on the policy's
    # output, 1 on the value's, zero biases; PyTorch's init otherwise
    cfg = mlp_cfg((16, 8), init="orthogonal", shared_trunk=shared_trunk)
    actor, critic = build_actor_critic(cfg, head("categorical"), Unbounded((4,)), Categorical(3))
    actor_layers, critic_layers = _linears(actor), _linears(critic)
    assert all(_orthogonal_with_gain(layer, 2**0.5) for layer in actor_layers[:-1] + critic_layers[:-1])
    assert _orthogonal_with_gain(actor_layers[-1], 0.01) and _orthogonal_with_gain(critic_layers[-1], 1.0)
    default, _ = build_actor_critic(mlp_cfg((16, 8)), head("categorical"), Unbounded((4,)), Categorical(3))
    assert not any(_orthogonal_with_gain(layer, gain) for layer in _linears(default) for gain in (2**0.5, 0.01))


def test_gaussian_mean_layer_gets_the_policy_gain():
    actor = build_actor(mlp_cfg((16,), init="orthogonal"), head("gaussian"), Unbounded((4,)), Bounded(-1.0, 1.0, (2,)))
    layers = _linears(actor)
    assert _orthogonal_with_gain(layers[0], 2**0.5) and _orthogonal_with_gain(layers[-1], 0.01)

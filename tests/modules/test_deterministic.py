"""The deterministic actor, its exploration noise, and the collector's uniform random start."""

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import Bounded, Categorical, Unbounded
from torchrl.envs import ExplorationType, set_exploration_type

from pg_modules.app.builders.modules import build_deterministic_actor
from pg_modules.envs.gym_vector import GymVectorEnv
from pg_modules.modules import action_half_range, deterministic_actor, exploration_noise, exploration_policy

LOW, HIGH = torch.tensor([-1.0, -2.0]), torch.tensor([1.0, 3.0])
SPEC = Bounded(LOW, HIGH, (2,))


def observations(n=4000, scale=1.0):
    return TensorDict({"observation": scale * torch.randn(n, 3)}, [n])


def test_actor_is_squashed_into_each_dims_bounds_and_deterministic():
    torch.manual_seed(0)
    actor = deterministic_actor(nn.Linear(3, 2), SPEC)
    with set_exploration_type(ExplorationType.RANDOM):
        action = actor(observations(scale=100.0))["action"]
    assert (action >= LOW).all() and (action <= HIGH).all()
    assert torch.allclose(action.amin(0), LOW, atol=1e-3) and torch.allclose(action.amax(0), HIGH, atol=1e-3)
    # the centre of the bounds at x = 0, the same action under every exploration type
    zero = TensorDict({"observation": torch.zeros(1, 3)}, [1])
    with torch.no_grad():
        nn.init.zeros_(actor.module[0].weight), nn.init.zeros_(actor.module[0].bias)
    torch.testing.assert_close(actor(zero)["action"], ((LOW + HIGH) / 2).unsqueeze(0))


def test_actor_on_unbounded_and_batched_specs_and_refuses_discrete_ones():
    net = nn.Linear(3, 2)
    actor = deterministic_actor(net, Unbounded((2,)))
    td = observations(8)
    torch.testing.assert_close(actor(td)["action"], net(td["observation"]))
    batched = deterministic_actor(nn.Linear(3, 2), Bounded(-1.0, 1.0, (8, 2)))  # 8 envs' spec
    assert batched(observations(8))["action"].shape == (8, 2)
    with pytest.raises(ValueError, match="continuous"):
        deterministic_actor(nn.Linear(3, 2), Categorical(2))


def test_build_deterministic_actor_from_the_network_config():
    net = OmegaConf.create({"name": "mlp", "hidden": [400, 300], "activation": "relu"})
    actor = build_deterministic_actor(net, Unbounded((8, 3)), Bounded(-2.0, 2.0, (8, 1)))
    linears = [m for m in actor.modules() if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(3, 400), (400, 300), (300, 1)]


def test_gaussian_noise_scales_with_each_dims_half_range_and_stays_in_bounds():
    torch.manual_seed(0)
    actor = deterministic_actor(nn.Linear(3, 2), SPEC)
    with torch.no_grad():
        nn.init.zeros_(actor.module[0].weight), nn.init.zeros_(actor.module[0].bias)  # mu(s) = centre
    policy = exploration_policy(actor, exploration_noise("gaussian", SPEC, sigma=0.2))
    with set_exploration_type(ExplorationType.RANDOM):
        noisy = policy(observations())["action"]
    torch.testing.assert_close(noisy.std(0), 0.2 * action_half_range(SPEC), rtol=0.05, atol=0)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        torch.testing.assert_close(policy(observations(10))["action"], ((LOW + HIGH) / 2).expand(10, 2))
    wide = exploration_policy(actor, exploration_noise("gaussian", SPEC, sigma=5.0))
    with set_exploration_type(ExplorationType.RANDOM):
        clipped = wide(observations())["action"]
    assert (clipped >= LOW).all() and (clipped <= HIGH).all() and (clipped == HIGH).any()


def test_noise_anneals_linearly_then_holds():
    noise = exploration_noise("gaussian", SPEC, sigma=0.3, sigma_end=0.1, annealing_frames=100)
    noise.step(50)
    assert float(noise.sigma) == pytest.approx(0.2)
    noise.step(100)
    assert float(noise.sigma) == pytest.approx(0.1)
    ou = exploration_noise("ou", SPEC, sigma=0.3, sigma_end=0.1, annealing_frames=100)
    ou.step(100)
    assert float(ou.module[-1].eps) == pytest.approx(1 / 3, rel=1e-5)
    assert exploration_noise("none", SPEC) is None
    with pytest.raises(ValueError, match="noise"):
        exploration_noise("uniform", SPEC)


def test_ou_noise_is_correlated_in_time_and_restarts_with_each_episode():
    torch.manual_seed(0)
    actor = deterministic_actor(nn.Linear(3, 2), Bounded(-10.0, 10.0, (2,)))
    with torch.no_grad():
        nn.init.zeros_(actor.module[0].weight), nn.init.zeros_(actor.module[0].bias)
    policy = exploration_policy(actor, exploration_noise("ou", Bounded(-10.0, 10.0, (2,)), sigma=0.5, dt=0.05))
    td = TensorDict({"observation": torch.zeros(64, 3), "step_count": torch.zeros(64, 1, dtype=torch.int64)}, [64])
    actions = []
    with set_exploration_type(ExplorationType.RANDOM):
        for _ in range(200):
            td = policy(td)
            actions.append(td["action"].clone())
            td["step_count"] += 1
        noise = torch.stack(actions)  # [T, envs, 2]
        lag1 = torch.corrcoef(torch.stack([noise[:-1].flatten(), noise[1:].flatten()]))[0, 1]
        assert lag1 > 0.9  # a Gaussian's would be ~0
        td["step_count"].zero_()  # a new episode: the process restarts from 0
        restarted = policy(td)["action"]
    assert restarted.abs().mean() < 0.2 * noise[-1].abs().mean()


def test_collector_takes_uniform_random_actions_for_the_first_frames():
    torch.manual_seed(0)
    env = GymVectorEnv("Pendulum-v1", 2)
    actor = deterministic_actor(nn.Linear(3, 1), env.action_spec)
    with torch.no_grad():
        nn.init.zeros_(actor.module[0].weight), nn.init.zeros_(actor.module[0].bias)  # mu(s) = 0
    collector = Collector(
        env, actor, frames_per_batch=100, total_frames=400, init_random_frames=200, auto_register_policy_transforms=False
    )
    batches = [batch["action"].clone() for batch in collector]
    collector.shutdown()
    random, policy = torch.cat(batches[:2]), torch.cat(batches[2:])
    assert random.abs().max() > 1.5 and random.std() > 0.9  # uniform on [-2, 2]: std 1.15
    assert (policy == 0).all()

"""Running observation normalisation / reward scaling: statistics, formulas, checkpoints, frozen
evaluation statistics, and use inside TorchRL's Collector (real MuJoCo / classic-control envs)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.envs.utils import RandomPolicy, check_env_specs

from pg_modules.app.builders.envs import make_env, make_eval_env
from pg_modules.envs import ObservationRunningNorm, RewardRunningScale, load_normalization_state_dict, normalization_state_dict

EPS = 1e-8


def cfg(env_id, num_envs=4, **kw):
    return OmegaConf.create({"backend": "gym", "id": env_id, "num_envs": num_envs, **kw})


def step_loop(env: EnvBase, actions):
    """``(first reset td, stacked step tds)`` of ``actions`` through ``step_and_maybe_reset``."""
    td = env.reset()
    first = td.clone()
    out = []
    for action in actions:
        td.set("action", action.clone())
        data, td = env.step_and_maybe_reset(td)
        out.append(data.clone())
    return first, torch.stack(out, 1)


def raw_observation_stream(first, data) -> np.ndarray:
    """Every observation the env emitted: first reset, each step's next ones, reset ones after dones."""
    rows = [first["observation"].numpy()]
    done = data["next", "done"].squeeze(-1)
    for t in range(data.shape[1]):
        rows.append(data["next", "observation"][:, t].numpy())
        if t + 1 < data.shape[1] and done[:, t].any():
            rows.append(data["observation"][:, t + 1][done[:, t]].numpy())
    return np.concatenate(rows).astype(np.float64)


def sb3_stats(x: np.ndarray, count=1e-4):
    """SB3's RunningMeanStd after one batch update from (0, 1, 1e-4): the pooled mean/var."""
    n = len(x)
    mean = x.mean(0) * n / (count + n)
    var = (count + x.var(0) * n + x.mean(0) ** 2 * count * n / (count + n)) / (count + n)
    return mean, var


@pytest.mark.parametrize("env_id,steps", [("InvertedPendulum-v5", 120), ("Pendulum-v1", 60)])
def test_observation_statistics(env_id, steps):
    raw_env = make_env(cfg(env_id), seed=0)
    actions = [raw_env.action_spec.rand() for _ in range(steps)]
    first, raw = step_loop(raw_env, actions)
    norm_env = make_env(cfg(env_id, normalize_observations=True, clip_observations=None), seed=0)
    check_env_specs(make_env(cfg(env_id, normalize_observations=True), seed=0))
    _, normed = step_loop(norm_env, actions)
    t = norm_env.transform[0]
    stream = raw_observation_stream(first, raw)
    if env_id == "InvertedPendulum-v5":
        assert raw["next", "done"].any()
    # merging batch after batch equals pooling everything at once
    mean, var = sb3_stats(stream)
    torch.testing.assert_close(t.mean, torch.from_numpy(mean), rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(t.var, torch.from_numpy(var), rtol=1e-7, atol=1e-9)
    assert float(t.count) == pytest.approx(len(stream) + 1e-4)
    # each step's observations count before they are normalised
    last = normed["next", "observation"][:, -1]
    if not raw["next", "done"][:, -1].any():
        expected = (raw["next", "observation"][:, -1].double() - t.mean) / (t.var + EPS).sqrt()
        torch.testing.assert_close(last, expected.float())
    # the environment's own entries are untouched
    for key in [("next", "reward"), ("next", "done"), ("next", "episode_reward"), ("next", "step_count")]:
        torch.testing.assert_close(normed[key], raw[key], rtol=0, atol=0)


def test_observation_clip_and_spec():
    env = make_env(cfg("InvertedPendulum-v5", normalize_observations=True, clip_observations=0.5), seed=0)
    check_env_specs(env)
    spec = env.observation_spec["observation"]
    assert spec.space.low.min().item() == -0.5 and spec.space.high.max().item() == 0.5
    td = env.rollout(50, break_when_any_done=False)
    assert td["observation"].abs().max() <= 0.5 and td["next", "observation"].abs().max() <= 0.5
    assert (td["next", "observation"].abs() == 0.5).any()


@pytest.mark.parametrize("env_id", ["InvertedPendulum-v5", "Pendulum-v1"])
def test_reward_scale_matches_sb3_formula(env_id):
    gamma, clip, steps = 0.9, 3.0, 150
    raw_env = make_env(cfg(env_id), seed=1)
    actions = [raw_env.action_spec.rand() for _ in range(steps)]
    _, raw = step_loop(raw_env, actions)
    env = make_env(cfg(env_id, normalize_rewards=True, reward_norm_gamma=gamma, clip_rewards=clip), seed=1)
    check_env_specs(make_env(cfg(env_id, normalize_rewards=True), seed=1))
    _, scaled = step_loop(env, actions)
    # SB3 VecNormalize: returns = returns * gamma + r; ret_rms.update(returns); r / sqrt(var + eps); returns[done] = 0
    r = raw["next", "reward"].squeeze(-1).double().numpy()
    done = raw["next", "done"].squeeze(-1).numpy()
    mean, var, count = 0.0, 1.0, 1e-4
    returns = np.zeros(r.shape[0])
    expected = np.zeros_like(r)
    for t in range(steps):
        returns = returns * gamma + r[:, t]
        bm, bv, n = returns.mean(), returns.var(), len(returns)
        delta, total = bm - mean, count + n
        mean, var, count = mean + delta * n / total, (var * count + bv * n + delta**2 * count * n / total) / total, total
        expected[:, t] = np.clip(r[:, t] / np.sqrt(var + EPS), -clip, clip)
        returns[done[:, t]] = 0.0
    torch.testing.assert_close(scaled["next", "reward"].squeeze(-1).double(), torch.from_numpy(expected), rtol=1e-6, atol=1e-6)
    # the episode statistics stay raw
    torch.testing.assert_close(scaled["next", "episode_reward"], raw["next", "episode_reward"], rtol=0, atol=0)
    if env_id == "InvertedPendulum-v5":
        assert done.any()


def test_constant_reward_scale():
    raw = make_env(cfg("Pendulum-v1"), seed=0)
    env = make_env(cfg("Pendulum-v1", reward_scale=0.1), seed=0)
    actions = [raw.action_spec.rand() for _ in range(20)]
    torch.testing.assert_close(step_loop(env, actions)[1]["next", "reward"], 0.1 * step_loop(raw, actions)[1]["next", "reward"])


def test_checkpoint_round_trip(tmp_path):
    config = cfg("InvertedPendulum-v5", normalize_observations=True, normalize_rewards=True)
    env = make_env(config, seed=0)
    env.rollout(200, break_when_any_done=False)
    state = normalization_state_dict(env)
    assert sorted(state) == ["0.count", "0.mean", "0.var", "1.return_count", "1.return_mean", "1.return_var"]
    torch.save({"env": state, "module": env.state_dict()}, tmp_path / "ckpt.pt")
    saved = torch.load(tmp_path / "ckpt.pt")

    restored = make_env(config, seed=0)
    load_normalization_state_dict(restored, saved["env"])
    for key, value in normalization_state_dict(env).items():
        torch.testing.assert_close(normalization_state_dict(restored)[key], value, rtol=0, atol=0)
    # TransformedEnv's own state_dict / load_state_dict carry the same buffers
    other = make_env(config, seed=0)
    other.load_state_dict(saved["module"])
    torch.testing.assert_close(other.transform[0].mean, env.transform[0].mean, rtol=0, atol=0)
    torch.testing.assert_close(other.transform[1].return_var, env.transform[1].return_var, rtol=0, atol=0)
    # the same statistics, seeds and actions: the same normalised data from here on
    env.set_seed(5)
    restored.set_seed(5)
    actions = [env.action_spec.rand() for _ in range(30)]
    a, b = step_loop(env, actions)[1], step_loop(restored, actions)[1]
    for key in [("next", "observation"), ("next", "reward")]:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    # a checkpoint of other options does not load silently
    with pytest.raises(KeyError, match="normalize_"):
        load_normalization_state_dict(make_env(cfg("InvertedPendulum-v5", normalize_observations=True), seed=0), state)


def test_eval_env_uses_frozen_training_statistics():
    config = cfg("InvertedPendulum-v5", normalize_observations=True, normalize_rewards=True)
    train = make_env(config, seed=0)
    train.rollout(100, break_when_any_done=False)
    evaluation = make_eval_env(config, train, seed=1, num_envs=3)
    norms = list(evaluation.transform)
    assert len(norms) == 1 and isinstance(norms[0], ObservationRunningNorm) and norms[0].frozen
    assert not any(isinstance(t, RewardRunningScale) for t in evaluation.transform)
    before = {k: v.clone() for k, v in normalization_state_dict(train).items()}
    td = evaluation.rollout(60, break_when_any_done=False)
    for key, value in normalization_state_dict(train).items():
        torch.testing.assert_close(value, before[key], rtol=0, atol=0)  # evaluation never updates
    t = train.transform[0]
    # rewards stay raw in evaluation (InvertedPendulum: 1 per step, 0 at a termination)
    torch.testing.assert_close(td["next", "reward"], (~td["next", "terminated"]).float())
    # training keeps updating the shared statistics; the evaluation env sees the current ones
    train.rollout(50, break_when_any_done=False)
    assert not torch.equal(t.mean, before["0.mean"])
    assert norms[0].mean is t.mean and torch.equal(norms[0].count, t.count)


def test_eval_observations_use_training_statistics():
    config = cfg("Pendulum-v1", normalize_observations=True)
    train = make_env(config, seed=0)
    train.rollout(100, break_when_any_done=False)
    evaluation = make_eval_env(config, train, seed=1, num_envs=3)
    raw = make_env(cfg("Pendulum-v1", 3), seed=1)
    t = train.transform[0]
    expected = ((raw.reset()["observation"].double() - t.mean) / (t.var + EPS).sqrt()).clamp(-10, 10).float()
    torch.testing.assert_close(evaluation.reset()["observation"], expected)


@pytest.mark.parametrize("backend", ["gym", "gym_wrapper"])
def test_collector_with_normalization(backend):
    config = cfg("InvertedPendulum-v5", 4, backend=backend, normalize_observations=True, normalize_rewards=True)
    check_env_specs(make_env(config, seed=0))
    env = make_env(config, seed=0)
    collector = Collector(env, RandomPolicy(env.full_action_spec), frames_per_batch=80, total_frames=800)
    batches = [b.clone() for b in collector]
    collector.shutdown()
    data = torch.cat(batches, 1)
    done = data["next", "done"].squeeze(-1)
    assert done.any()
    # observation statistics: the first reset + every step + the reset observations of finished sub-envs
    count = normalization_state_dict(env)["0.count"]
    assert float(count) == pytest.approx(4 + 800 + int(done.sum()) + 1e-4, abs=1e-3)
    # episode statistics stay raw: InvertedPendulum gives 1 per step, 0 at a termination
    expected = data["next", "step_count"] - data["next", "terminated"].long()
    torch.testing.assert_close(data["next", "episode_reward"], expected.float())
    reward = data["next", "reward"]
    assert not ((reward == 0) | (reward == 1)).all()  # the rewards are scaled

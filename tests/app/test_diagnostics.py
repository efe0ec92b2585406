"""Gradient-variance diagnostics (pg_modules.app.diagnostics): the math on constructed cases, the real
entry point on CartPole, a checkpoint of a real (tiny) training run as the snapshot, and the errors."""

from __future__ import annotations

import csv
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from torchrl.data import Categorical

from pg_modules.advantages.functional import discounted_return, generalized_advantage_estimate
from pg_modules.app import diagnostics as D
from pg_modules.app.config import CONF_DIR, ConfigError
from pg_modules.app.trainers import OnPolicyTrainer
from pg_modules.modules import categorical_actor
from tests.helpers import ROOT, compose_cfg

TINY = [
    "diagnostics.batches=40",
    "diagnostics.episodes_per_batch=5",
    "diagnostics.reference_episodes=400",
    "diagnostics.reference_chunks=10",
    "diagnostics.critic_episodes=60",
    "diagnostics.critic_steps=200",
    "diagnostics.num_envs=16",
]


def diagnostics_cfg(*overrides: str):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose("diagnostics", overrides=list(overrides))


def run_diagnostics(*overrides: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    return subprocess.run(
        [sys.executable, "-m", "pg_modules.app.diagnostics", *overrides],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


@pytest.fixture(scope="module")
def checkpoint_dir(tmp_path_factory):
    """A real (tiny) train.py run's folder: REINFORCE with its V baseline on CartPole."""
    run_dir = tmp_path_factory.mktemp("reinforce_run")
    cfg = compose_cfg(
        "total_frames=600", "env.num_envs=2", "eval.episodes=1", "collector.episodes_per_batch=2", "logger.progress_bar=false"
    )
    OnPolicyTrainer(cfg, run_dir).train()
    assert (run_dir / "checkpoint.pt").is_file()
    return run_dir


# ----------------------------------------------------------------------------- math
def test_statistics_are_numpys():
    grads = torch.randn(7, 5, dtype=torch.float64) * torch.tensor([1.0, 2.0, 3.0, 0.1, 5.0], dtype=torch.float64) + 1.0
    reference = torch.randn(5, dtype=torch.float64)
    stats = D.gradient_statistics(grads, reference)
    g, mean = grads.numpy(), grads.numpy().mean(0)
    assert stats["total_variance"] == pytest.approx(np.var(g, axis=0, ddof=1).sum())
    assert stats["total_variance"] == pytest.approx(np.trace(np.cov(g, rowvar=False)))
    assert stats["mean_norm"] == pytest.approx(np.linalg.norm(mean))
    assert stats["cosine"] == pytest.approx(mean @ reference.numpy() / np.linalg.norm(mean) / np.linalg.norm(reference.numpy()))
    assert stats["noise_to_signal"] == pytest.approx(stats["total_variance"] / np.linalg.norm(mean) ** 2)


def _pool(lengths, obs_dim=3, seed=0):
    gen = torch.Generator().manual_seed(seed)
    T = sum(lengths)
    done = torch.zeros(T, dtype=torch.bool)
    done[torch.tensor(lengths).cumsum(0) - 1] = True
    obs = torch.randn(T, obs_dim, generator=gen)
    return D.Episodes(
        obs,
        torch.randn(T, obs_dim, generator=gen),
        torch.randint(2, (T,), generator=gen),
        torch.rand(T, generator=gen),
        done,
        done.clone(),
        torch.tensor(lengths),
    )


def test_batch_gradients_are_the_mean_of_per_episode_score_gradients():
    """The batched (vmapped) backward equals a plain loop: per episode sum_t grad log pi * w_t, averaged per batch."""
    torch.manual_seed(0)
    actor = categorical_actor(torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Tanh(), torch.nn.Linear(4, 2)), Categorical(2))
    pool = _pool([3, 5, 2, 4, 1])
    weights = torch.randn(2, len(pool.reward))
    grads = D.batch_gradients(actor, pool, weights, group=2)  # batches of episodes {0, 1}, {2, 3}, {4}
    assert grads.shape == (2, 3, sum(p.numel() for p in actor.parameters()))
    params = list(actor.parameters())
    starts = pool.starts.tolist()
    for c in range(2):
        for b, episodes in enumerate([[0, 1], [2, 3], [4]]):
            total = 0
            for e in episodes:
                lo, hi = starts[e], starts[e] + int(pool.lengths[e])
                logp = D.log_prob(actor, pool.observation[lo:hi], pool.action[lo:hi])
                g = torch.autograd.grad((logp * weights[c, lo:hi]).sum(), params)
                total = total + torch.cat([x.reshape(-1) for x in g])
            torch.testing.assert_close(grads[c, b], total / len(episodes))


def test_weights_are_our_estimators():
    pool = _pool([4, 6, 3])
    rows = D.choices(lambdas=[1.0, 0.5], nstep=2)
    keys = [row.key for row in rows]
    zero = D.choice_weights(pool, rows, gamma=0.9, lambdas=[1.0, 0.5], nstep=2, value=None, batch_episodes=2)
    w = dict(zip(keys, zero, strict=True))
    # with V = 0: the V baseline and GAE(1) are the discounted reward-to-go, TD(0) the reward
    torch.testing.assert_close(w["value_baseline"], w["discounted_rtg"])
    torch.testing.assert_close(w["gae_1"], w["discounted_rtg"])
    torch.testing.assert_close(w["td0"], pool.reward)
    # the batch-mean baseline centres each batch (episodes {0, 1}, then {2}) over its steps
    assert abs(float(w["batch_mean_baseline"][:10].mean())) < 1e-5 and abs(float(w["batch_mean_baseline"][10:].mean())) < 1e-5
    torch.testing.assert_close(
        w["discounted_rtg"][:10] - w["batch_mean_baseline"][:10], w["discounted_rtg"][:10].mean().expand(10)
    )
    # the total return is every step's episode return; the reward-to-go sums the rest of the episode
    assert torch.allclose(w["total_return"][:4], pool.reward[:4].sum().expand(4))
    assert torch.allclose(w["reward_to_go"][4:10], pool.reward[4:10].flip(0).cumsum(0).flip(0))
    # with a V: GAE as pg_modules.advantages.functional computes it
    value = lambda obs: obs[:, 0]  # noqa: E731
    v = D.choice_weights(pool, rows, gamma=0.9, lambdas=[1.0, 0.5], nstep=2, value=value)
    tm = D.time_major
    expected, _ = generalized_advantage_estimate(
        0.9, 0.5, tm(pool.observation[:, 0]), tm(pool.next_observation[:, 0]), tm(pool.reward), tm(pool.done), tm(pool.terminated)
    )
    torch.testing.assert_close(v[keys.index("gae_0.5")], expected.reshape(-1))
    disc = discounted_return(tm(pool.reward), tm(pool.done), 0.9).reshape(-1)
    torch.testing.assert_close(v[keys.index("value_baseline")], disc - pool.observation[:, 0])


def test_episodes_are_whole_and_in_order():
    cfg = compose_cfg()
    from pg_modules.app.algorithms import build_model
    from pg_modules.app.builders.envs import make_env

    env = make_env(cfg.env, seed=0, num_envs=3, evaluation=True)
    actor, _ = build_model(cfg, env)
    pool = D.collect_episodes(env, actor, 7)
    assert len(pool) == 7 and int(pool.lengths.sum()) == len(pool.reward)
    ends = pool.done.nonzero().flatten()
    assert torch.equal(ends, pool.lengths.cumsum(0) - 1)  # done exactly at each episode's last step
    assert bool((pool.reward == 1).all()) and bool(pool.terminated[ends].all())  # a fresh policy never lasts 500 steps
    # the next observation of a step is the observation of the following step inside an episode
    inside = torch.ones(len(pool.reward), dtype=torch.bool)
    inside[ends] = False
    torch.testing.assert_close(pool.next_observation[:-1][inside[:-1]], pool.observation[1:][inside[:-1]])


# ----------------------------------------------------------------------------- CartPole
def test_cartpole_fresh_policy(tmp_path):
    cfg = diagnostics_cfg("env=cartpole", *TINY)
    results = D.run(cfg, tmp_path, log=lambda *_: None)
    ((name, result),) = results.items()
    rows = {s["choice"].key: s for s in result["rows"]}
    assert list(rows) == [c.key for c in D.CHOICES]
    # causality: dropping the rewards before each step removes variance, keeps the direction (both unbiased)
    assert rows["reward_to_go"]["total_variance"] < 0.6 * rows["total_return"]["total_variance"]
    assert rows["total_return"]["cosine"] > 0.8 and rows["reward_to_go"]["cosine"] > 0.9  # seeds 0-3: >= 0.89, >= 0.97
    assert rows["total_return"]["relative_variance"] == 1.0
    table = (tmp_path / "gradient_variance.md").read_text()
    for choice in D.CHOICES:
        assert f"| {choice.label} |" in table
    with open(tmp_path / "gradient_variance.csv") as f:
        assert [row["choice"] for row in csv.DictReader(f)] == [c.key for c in D.CHOICES]
    png = tmp_path / "gradient_variance.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_checkpoint_snapshot_through_the_entry_point(checkpoint_dir, tmp_path):
    """`python -m pg_modules.app.diagnostics` with a real run's checkpoint: both snapshots, the checkpoint's weights."""
    out = tmp_path / "out"
    proc = run_diagnostics(
        "env=cartpole",
        f"diagnostics.checkpoint={checkpoint_dir}",
        f"hydra.run.dir={out}",
        "diagnostics.critic=checkpoint",
        "diagnostics.batches=5",
        "diagnostics.episodes_per_batch=2",
        "diagnostics.reference_episodes=20",
        "diagnostics.reference_chunks=4",
        "diagnostics.critic_episodes=10",
        "diagnostics.critic_steps=5",
        "diagnostics.num_envs=4",
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    table = (out / "gradient_variance.md").read_text()
    assert "## fresh policy (seed 0)" in table and "## checkpoint (" in table and "the checkpoint's critic" in table
    assert "| GAE lambda 0.99 |" in proc.stdout
    with open(out / "gradient_variance.csv") as f:
        snapshots = [row["snapshot"] for row in csv.DictReader(f)]
    assert len(snapshots) == 2 * len(D.CHOICES) and snapshots[-1].startswith("checkpoint")
    assert (out / "gradient_variance.png").is_file() and (out / ".hydra" / "config.yaml").is_file()  # out: the Hydra run dir


def test_the_checkpoint_snapshot_has_the_trained_weights(checkpoint_dir):
    from pg_modules.app.builders.envs import make_env
    from pg_modules.app.trainers.checkpoint import load_checkpoint

    saved = load_checkpoint(checkpoint_dir)
    cfg = compose_cfg()
    actor, critic = D.load_snapshot(saved, make_env(cfg.env, num_envs=2))
    weight = saved["loss"]["actor_network_params.module.0.module.0.weight"]
    assert torch.equal(next(actor.parameters()), weight)
    assert torch.equal(next(critic.parameters()), saved["loss"]["critic_network_params.module.0.weight"])


def test_the_fresh_snapshot_is_train_pys_initial_policy(tmp_path):
    trainer = OnPolicyTrainer(compose_cfg("seed=3", "logger.progress_bar=false"), tmp_path)
    actor, env = D.fresh_snapshot(diagnostics_cfg("seed=3"))
    assert all(torch.equal(a, b) for a, b in zip(actor.parameters(), trainer.actor.parameters(), strict=True))
    assert env.batch_size == (32,)  # diagnostics.num_envs
    trainer.collector.shutdown()


# ----------------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "override, field",
    [
        ("diagnostics.batches=1", "diagnostics.batches"),
        ("diagnostics.episodes_per_batch=0", "diagnostics.episodes_per_batch"),
        ("diagnostics.lambdas=[0.9,1.5]", "diagnostics.lambdas"),
        ("diagnostics.gamma=-0.1", "diagnostics.gamma"),
        ("diagnostics.nstep=0", "diagnostics.nstep"),
        ("diagnostics.critic=mine", "diagnostics.critic"),
        ("diagnostics.critic=checkpoint", "diagnostics.critic"),
        ("diagnostics.reference_chunks=5000", "diagnostics.reference_chunks"),
        ("diagnostics.checkpoint=/nonexistent/run", "diagnostics.checkpoint"),
        ("diagnostics.checkpoint=/", "diagnostics.checkpoint"),  # a folder without checkpoint.pt: no search under it
        ("diagnostics.out=''", "diagnostics.out"),
        ("algo=ddpg", "algo.name"),
    ],
)
def test_bad_values_name_their_field(override, field, tmp_path):
    with pytest.raises(ConfigError, match=f"^{field} = "):
        D.run(diagnostics_cfg(override), tmp_path / "out")
    assert not (tmp_path / "out").exists()  # stopped before anything was built or written


def test_a_checkpoint_of_another_action_space_is_refused(checkpoint_dir, tmp_path):
    with pytest.raises(ConfigError, match="^diagnostics.checkpoint = .*discrete actions.*continuous actions"):
        D.run(diagnostics_cfg("env=pendulum", f"diagnostics.checkpoint={checkpoint_dir}"), tmp_path / "out")
    with pytest.raises(ConfigError, match=r"^diagnostics.checkpoint = .*network.hidden=\[64, 64\]"):
        D.run(diagnostics_cfg("network.hidden=[32]", f"diagnostics.checkpoint={checkpoint_dir}"), tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_missing_checkpoint_exits_2_with_one_line(tmp_path):
    proc = run_diagnostics(
        "env=cartpole",
        f"diagnostics.checkpoint={tmp_path / 'missing'}",
        f"diagnostics.out={tmp_path / 'out'}",
        f"hydra.run.dir={tmp_path / 'hydra'}",
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("config error: diagnostics.checkpoint = "), proc.stderr
    assert not (tmp_path / "out").exists()


def test_conf_composes_the_train_config():
    cfg = diagnostics_cfg("env=pendulum", "algo=a2c")
    assert cfg.env.name == "pendulum" and cfg.head.name == "gaussian" and cfg.algo.name == "a2c"
    assert OmegaConf.select(cfg, "diagnostics.lambdas") == [0.9, 0.95, 0.99]

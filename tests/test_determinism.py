"""Determinism: the same config and seed twice on the CPU give byte-identical metrics files and
equal final weights, for REINFORCE, A2C and PPO (CartPole) and DDPG (Pendulum); another seed
gives other metrics.

Every CSV under ``logs/scalars`` is compared byte for byte except those of :data:`WALL_CLOCK`
(frames/s and wall time: they measure the machine, not the run). The trainer seeds torch, numpy
and Python's ``random`` itself, so the in-process pairs scramble all three global generators
before each run (differently each time): what the process did before must not matter. One
pair goes through ``train.py`` in two subprocesses with different ``PYTHONHASHSEED``.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch

from pg_modules.app.trainers import trainer_class
from pg_modules.app.trainers.checkpoint import load_checkpoint
from tests.helpers import compose_cfg, run_cli

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

#: the CSVs that hold wall-clock quantities, the only ones allowed to differ between two runs
WALL_CLOCK = frozenset({"train/fps.csv", "train/wall_time.csv", "eval/wall_time.csv"})

COMMON = (
    "logger.progress_bar=false",
    "logger.interval_frames=200",
    "eval.episodes=2",
    "eval.max_steps=200",
    "checkpoint.interval_frames=0",
    "eval.stop_when_solved=false",
)
CASES = {
    "reinforce": ("algo=reinforce", "total_frames=3000", "eval.interval_frames=1500"),
    "a2c": ("algo=a2c", "total_frames=3000", "eval.interval_frames=1500"),
    "ppo": (
        "algo=ppo",
        "total_frames=2048",
        "collector.steps_per_env=64",
        "algo.epochs=2",
        "algo.minibatch_size=128",
        "eval.interval_frames=1024",
    ),
    # updates from frame 200 on (400 of them), noisy actions after the uniform random start
    "ddpg": (
        "algo=ddpg",
        "env=pendulum",
        "total_frames=600",
        "algo.init_random_frames=200",
        "algo.learning_starts=200",
        "algo.batch_size=32",
        "network.hidden=[32]",
        "eval.interval_frames=300",
        "algo.save_buffer=false",
    ),
}


def scramble_global_rngs(salt: int) -> None:
    """Leave torch's, numpy's and Python's global generators somewhere a run must not depend on."""
    torch.manual_seed(1000 + salt)
    torch.rand(17 * salt + 1)
    np.random.seed(2000 + salt)
    np.random.rand(13 * salt + 1)
    random.seed(3000 + salt)
    random.random()


def train_in_process(run_dir, *overrides: str):
    cfg = compose_cfg(*overrides)
    return trainer_class(cfg.algo.name)(cfg, run_dir).train()


def scalar_files(run_dir) -> dict[str, bytes]:
    root = run_dir / "logs" / "scalars"
    return {path.relative_to(root).as_posix(): path.read_bytes() for path in sorted(root.rglob("*.csv"))}


def assert_same_metrics(first, second) -> None:
    a, b = scalar_files(first), scalar_files(second)
    assert a.keys() == b.keys()
    assert WALL_CLOCK <= a.keys(), "a wall-clock file was renamed: update WALL_CLOCK"
    assert {"train/episode_reward.csv", "eval/reward_mean.csv"} <= a.keys()
    differ = sorted(name for name in a if name not in WALL_CLOCK and a[name] != b[name])
    assert not differ, f"metrics differ between two runs of the same config and seed: {differ}"
    assert all(a[name].count(b"\n") >= 1 for name in a)  # every file has rows


def assert_same_weights(first, second) -> None:
    a, b = load_checkpoint(first), load_checkpoint(second)
    assert (a["frames"], a["updates"]) == (b["frames"], b["updates"])
    assert a["loss"].keys() == b["loss"].keys()
    for name in a["loss"]:  # equal_nan: an unused running-mean baseline stays NaN
        torch.testing.assert_close(a["loss"][name], b["loss"][name], rtol=0, atol=0, equal_nan=True, msg=name)
    torch.testing.assert_close(a["optimizer"]["state"], b["optimizer"]["state"], rtol=0, atol=0)
    assert (a["running_reward"], a["last_eval"]) == (b["running_reward"], b["last_eval"])


@pytest.mark.parametrize("algo", list(CASES))
def test_same_config_and_seed_give_identical_metrics_and_weights(tmp_path, algo):
    overrides = (*CASES[algo], *COMMON)
    scramble_global_rngs(1)
    first = train_in_process(tmp_path / "first", *overrides)
    scramble_global_rngs(2)
    second = train_in_process(tmp_path / "second", *overrides)
    assert first["frames"] == second["frames"] and first["eval_reward"] == second["eval_reward"]
    assert_same_metrics(tmp_path / "first", tmp_path / "second")
    assert_same_weights(tmp_path / "first", tmp_path / "second")


def test_another_seed_gives_other_metrics(tmp_path):
    overrides = (*CASES["a2c"], *COMMON)
    train_in_process(tmp_path / "seed0", *overrides, "seed=0")
    train_in_process(tmp_path / "seed1", *overrides, "seed=1")
    a, b = scalar_files(tmp_path / "seed0"), scalar_files(tmp_path / "seed1")
    for name in ("train/loss_objective.csv", "train/loss_critic.csv", "train/grad_norm.csv", "train/episode_reward.csv"):
        assert a[name] != b[name], name
    weights0, weights1 = load_checkpoint(tmp_path / "seed0")["loss"], load_checkpoint(tmp_path / "seed1")["loss"]
    assert any(not torch.equal(weights0[name], weights1[name]) for name in weights0 if weights0[name].is_floating_point())


@pytest.mark.slow  # a CLI subprocess run (10-20 s): pytest -m slow, which .ci/run runs
def test_cli_runs_are_identical(tmp_path, monkeypatch):
    """The whole ``train.py`` path, in two fresh processes with different string-hash seeds."""
    overrides = (*CASES["a2c"], *COMMON)
    for name, hash_seed in (("first", "1"), ("second", "2")):
        monkeypatch.setenv("PYTHONHASHSEED", hash_seed)
        result = run_cli(*overrides, f"hydra.run.dir={tmp_path / name}")
        assert result.returncode == 0, result.stderr[-3000:]
    assert_same_metrics(tmp_path / "first", tmp_path / "second")
    assert_same_weights(tmp_path / "first", tmp_path / "second")

"""threads=auto for a run: one thread on one usable core, else measured on the run's network
with 1 and with every usable core, cached, logged; explicit counts are set as they are."""

import json
import logging
import os
import time

import pytest
import torch

from pg_modules.app.builders import precision as cache_module
from pg_modules.app.builders.envs import make_env
from pg_modules.app.builders.threads import THREADS_CACHE_SECONDS, collection_threads, threads_choice, usable_cores
from pg_modules.app.config import ConfigError
from pg_modules.app.config.validation import validate
from pg_modules.app.trainers import OnPolicyTrainer
from tests.helpers import compose_cfg

CPU = torch.device("cpu")
CARTPOLE = ("algo=a2c", "env=cartpole", "env.num_envs=2", "collector.steps_per_env=4")
TWO_CORES = usable_cores() >= 2


@pytest.fixture(autouse=True)
def _threads_restored():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(cache_module.CACHE_VARIABLE, str(tmp_path / "cache"))
    return tmp_path / "cache" / "precision.json"


def choose(*overrides):
    cfg = compose_cfg(*CARTPOLE, *overrides)
    return threads_choice(cfg, make_env(cfg.env, seed=0), CPU)


@pytest.mark.parametrize("count", [1, 2])
def test_an_explicit_count_is_set(cache, count):
    choice = choose(f"threads={count}")
    assert choice.count == count == torch.get_num_threads() and choice.note == f"threads={count}"
    assert not cache.exists()


def test_zero_keeps_torchs_default(cache):
    torch.set_num_threads(1)
    choice = choose("threads=0")
    assert choice.count is None and choice.note == "threads=0" and torch.get_num_threads() == 1


def test_one_usable_core_is_one_thread_without_timing(cache):
    cores = os.sched_getaffinity(0)
    torch.set_num_threads(2)
    os.sched_setaffinity(0, {min(cores)})  # the process confined to one core, as by taskset -c 0
    try:
        choice = choose("threads=auto")
    finally:
        os.sched_setaffinity(0, cores)
    assert choice.count == 1 == torch.get_num_threads() and choice.note == "threads=auto: 1 (1 usable core)"
    assert not cache.exists()


@pytest.mark.skipif(not TWO_CORES, reason="needs two usable cores")
def test_auto_measures_once_then_reads_the_cache(cache):
    first = choose("threads=auto")
    (key, timings), *others = json.loads(cache.read_text()).items()
    cores = usable_cores()
    assert not others and key.startswith(f"threads [1, {cores}]; ") and set(timings) == {"1", str(cores), "measured_at"}
    assert first.note.startswith(f"threads=auto: {first.count} (float32 forward+backward of network=mlp on 8 observations: ")
    assert first.note.endswith("; measured)") and torch.get_num_threads() == first.count
    second = choose("threads=auto")
    assert second.count == first.count and second.note.endswith(f"; cached in {cache})")


@pytest.mark.skipif(not TWO_CORES, reason="needs two usable cores")
@pytest.mark.parametrize("age", [THREADS_CACHE_SECONDS + 1, -60.0, None])
def test_auto_measures_again_after_the_cache_time(cache, age):
    """An entry older than THREADS_CACHE_SECONDS, from the future (a clock set back) or without a
    time (written before entries had one) is measured again, and the new timings replace it."""
    choose("threads=auto")
    key, timings = next(iter(json.loads(cache.read_text()).items()))
    stale = {name: 1.0 for name in timings if name != "measured_at"}
    if age is not None:
        stale["measured_at"] = time.time() - age
    cache.write_text(json.dumps({key: stale}))
    again = choose("threads=auto")
    assert again.note.endswith("; measured)")
    fresh = json.loads(cache.read_text())[key]
    assert fresh["1"] != 1.0 and 0 <= time.time() - fresh["measured_at"] < 60


@pytest.mark.skipif(not TWO_CORES, reason="needs two usable cores")
def test_the_cached_timings_decide_and_the_run_logs_them(cache, tmp_path, caplog):
    choose("threads=auto")
    key = next(iter(json.loads(cache.read_text())))
    cores = usable_cores()
    for timings, count in (({"1": 3e-3, str(cores): 1e-3}, cores), ({"1": 1e-3, str(cores): 0.95e-3}, 1)):
        cache.write_text(json.dumps({key: {**timings, "measured_at": time.time()}}))
        cfg = compose_cfg(*CARTPOLE, "threads=auto", "total_frames=16", "logger.progress_bar=false", "precision=float32")
        trainer = OnPolicyTrainer(cfg, tmp_path / f"run{count}")
        assert torch.get_num_threads() == count
        with caplog.at_level(logging.INFO, logger="pg_modules"):
            trainer.train()
        line = next(r.getMessage() for r in reversed(caplog.records) if r.getMessage().startswith("machine: "))
        assert f"torch threads: {count}; threads=auto: {count} (float32 forward+backward" in line
        assert f"1 thread {timings['1'] * 1e3:.2f} ms, {cores} threads {timings[str(cores)] * 1e3:.2f} ms" in line


@pytest.mark.parametrize("value", ["-1", "many", "true", "1.5"])
def test_bad_values_are_refused_by_name(value):
    with pytest.raises(ConfigError, match=r"^threads = .*: must be auto or an integer >= 0 \(0: torch's default\)$"):
        validate(compose_cfg(*CARTPOLE, f"threads={value}"))


def test_auto_is_the_default():
    cfg = compose_cfg(*CARTPOLE)
    assert cfg.threads == "auto"
    validate(cfg)


# ---------------------------------------------------------------- collector.threads
@pytest.mark.parametrize(
    "overrides, device, expected",
    [
        (("env=pong", "algo=reinforce"), "cpu", 1),  # the ALE's threads step the env, small tensors between
        (("env=pong", "algo=reinforce", "collector=multi_sync"), "cpu", 3),  # the policy runs in the workers
        (("env=pong", "algo=reinforce"), "cuda", 3),  # the policy runs on the GPU
        (("env=atari", "algo=a2c"), "cpu", 3),  # the Nature CNN: its update lost what collection gained
        (("env=cartpole", "algo=a2c"), "cpu", 3),  # a Python env: the run's threads
        (("env=cartpole", "algo=a2c", "collector.threads=2"), "cpu", 2),
        (("env=atari", "algo=a2c", "collector.threads=4"), "cpu", 4),
    ],
)
def test_collection_threads(overrides, device, expected):
    cfg = compose_cfg(*overrides)
    validate(cfg)
    assert collection_threads(cfg, torch.device(device), 3) == expected


@pytest.mark.parametrize("value", ["0", "-1", "many", "true", "1.5"])
def test_bad_collection_threads_are_refused_by_name(value):
    with pytest.raises(
        ConfigError, match=r"^collector\.threads = .*: must be auto or an integer >= 1 \(torch's threads while collecting\)$"
    ):
        validate(compose_cfg(*CARTPOLE, f"collector.threads={value}"))


def test_a_run_collects_with_its_collection_threads_and_updates_with_its_own(tmp_path, caplog):
    """Torch's thread count seen by the collection policy and by the loss in a real A2C Pong run
    (threads=2, collector.threads=1): 1 while collecting, 2 in the updates, and logged."""
    cfg = compose_cfg(
        "algo=a2c",
        "env=atari",
        "env.num_envs=2",
        "threads=2",
        "collector.threads=1",
        "total_frames=40",
        "eval.episodes=1",
        "eval.max_steps=10",
        "logger.progress_bar=false",
        "checkpoint.interval_frames=0",
    )
    trainer = OnPolicyTrainer(cfg, tmp_path / "run")
    seen = {"collection": set(), "update": set()}
    trainer.collection_policy.register_forward_pre_hook(lambda *_: seen["collection"].add(torch.get_num_threads()))
    trainer.loss.register_forward_pre_hook(lambda *_: seen["update"].add(torch.get_num_threads()))
    with caplog.at_level(logging.INFO, logger="pg_modules"):
        result = trainer.train()
    assert result["updates"] >= 2
    assert seen == {"collection": {1}, "update": {2}}
    assert torch.get_num_threads() == 2
    line = next(r.getMessage() for r in caplog.records if r.getMessage().startswith("machine: "))
    assert "threads=2; collection: collector.threads=1: 1" in line

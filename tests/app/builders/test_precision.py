"""precision=auto for a run: measured on the run's network, cached per machine and network,
logged with both timings; explicit precisions and a CPU without bf16 time nothing."""

import json
import logging
import os

import pytest
import torch

from pg_modules.app.builders import precision as choice_module
from pg_modules.app.builders.envs import make_env
from pg_modules.app.builders.precision import cache_file, precision_choice, timing_batch
from pg_modules.app.trainers import OnPolicyTrainer
from pg_modules.modules import precision as precision_module
from tests.helpers import compose_cfg

CPU = torch.device("cpu")
CARTPOLE = ("algo=a2c", "env=cartpole", "env.num_envs=2", "collector.steps_per_env=4")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A cache folder of this test's own, on a CPU that reports AVX-512 bf16."""
    monkeypatch.setenv(choice_module.CACHE_VARIABLE, str(tmp_path / "cache"))
    monkeypatch.setattr(choice_module, "bf16_capable", lambda device: True)
    return tmp_path / "cache" / "precision.json"


def choose(*overrides):
    cfg = compose_cfg(*CARTPOLE, *overrides)
    return precision_choice(cfg, make_env(cfg.env, seed=0), CPU)


def test_auto_measures_once_then_reads_the_cache(cache):
    first = choose()
    assert cache_file() == cache and cache.exists()
    (key, timings), *others = json.loads(cache.read_text()).items()
    assert not others and set(timings) == {"float32", "bfloat16"}
    assert '"hidden": [64, 64]' in key  # the network config is in the key
    assert f"{torch.get_num_threads()} threads" in key and "batch 8" in key
    assert first.note.startswith("precision=auto: ") and first.note.endswith("; measured)")
    assert "float32 " in first.note and " ms, bfloat16 " in first.note
    second = choose()
    assert second.dtype == first.dtype and second.note.endswith(f"; cached in {cache})")
    assert json.loads(cache.read_text()) == {key: timings}  # read, not measured again


def test_the_cached_timings_decide(cache):
    choose()
    key = next(iter(json.loads(cache.read_text())))
    for timings, dtype in (
        ({"float32": 2e-3, "bfloat16": 1e-3}, torch.bfloat16),
        ({"float32": 1e-3, "bfloat16": 2e-3}, torch.float32),
    ):
        cache.write_text(json.dumps({key: timings}))
        assert choose().dtype == dtype


def test_another_network_or_batch_is_measured_anew(cache):
    choose()
    choose("network.hidden=[32]")
    choose("collector.steps_per_env=8")
    keys = list(json.loads(cache.read_text()))
    assert len(keys) == 3 and any("batch 16" in key for key in keys) and any("[32]" in key for key in keys)


@pytest.mark.parametrize("content", ["{not json", '["a list"]', '{"x": 1}', "\x00\x01binary"])
def test_a_damaged_cache_is_measured_anew_and_rewritten(cache, content):
    cache.parent.mkdir(parents=True)
    cache.write_text(content)
    assert choose().note.endswith("; measured)")
    assert len([k for k, v in json.loads(cache.read_text()).items() if isinstance(v, dict)]) == 1
    key = next(k for k, v in json.loads(cache.read_text()).items() if isinstance(v, dict))
    cache.write_text(json.dumps({key: {"float32": -1, "bfloat16": "fast"}}))  # values no timing can have
    assert choose().note.endswith("; measured)")


def test_an_unwritable_cache_still_chooses(tmp_path, monkeypatch):
    monkeypatch.setenv(choice_module.CACHE_VARIABLE, "/proc/pg_modules_cache")
    monkeypatch.setattr(choice_module, "bf16_capable", lambda device: True)
    assert choose().note.endswith("; measured)")
    assert not os.path.exists("/proc/pg_modules_cache")


def test_measuring_leaves_the_rng_streams_as_they_were(cache):
    torch.manual_seed(3)
    choose()  # measured: builds and times a throwaway network
    after_measuring = torch.rand(4)
    torch.manual_seed(3)
    choose()  # cached: builds nothing
    assert torch.equal(torch.rand(4), after_measuring)


def test_explicit_precisions_and_plain_cpus_time_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv(choice_module.CACHE_VARIABLE, str(tmp_path))
    assert choose("precision=bfloat16").dtype == torch.bfloat16
    assert choose("precision=float32").note == "precision=float32"
    monkeypatch.setattr(precision_module, "cpu_bf16_support", lambda: "none")
    none = choose("precision=auto")
    assert none.dtype == torch.float32 and none.note == "precision=auto: float32 (cpu has no bfloat16 instructions)"
    assert not (tmp_path / "precision.json").exists()


@pytest.mark.parametrize(
    "overrides, expected",
    [
        (("algo=a2c", "env=cartpole", "env.num_envs=3", "collector.steps_per_env=5"), 15),
        (("algo=ppo", "env=cartpole", "algo.minibatch_size=32"), 32),
        (("algo=ddpg", "env=pendulum", "algo.batch_size=100"), 100),
        (("algo=ddpg", "env=pendulum", "algo.batch_size=4096"), 256),  # at most MAX_TIMING_BATCH
        (("algo=reinforce", "env=cartpole", "collector.frames_per_batch=128"), 128),
    ],
)
def test_timing_batch_is_the_update_batch(overrides, expected):
    cfg = compose_cfg(*overrides)
    assert timing_batch(cfg, make_env(cfg.env, seed=0)) == expected


def test_a_run_logs_its_choice_and_trains_in_it(cache, tmp_path, caplog):
    cfg = compose_cfg(*CARTPOLE, "total_frames=16", "logger.progress_bar=false")
    OnPolicyTrainer(cfg, tmp_path / "first")  # measures this network under the run's threads
    (key, _), *_ = json.loads(cache.read_text()).items()
    cache.write_text(json.dumps({key: {"float32": 3e-3, "bfloat16": 1e-3}}))  # bf16 3x faster here
    trainer = OnPolicyTrainer(cfg, tmp_path / "run")
    assert trainer.precision == torch.bfloat16
    assert any(isinstance(m, precision_module.Autocast) for m in trainer.actor.modules())
    with caplog.at_level(logging.INFO, logger="pg_modules"):
        trainer.train()
    line = next(r.getMessage() for r in caplog.records if r.getMessage().startswith("machine: "))
    assert (
        "precision=auto: bfloat16 (forward+backward of network=mlp on 8 observations: float32 3.00 ms, bfloat16 1.00 ms" in line
    )

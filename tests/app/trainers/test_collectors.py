"""The ``collector=`` group (pg_modules.app.trainers.collectors): TorchRL's multi-process collectors
with 2 workers in the real trainers, their batch layout, and the policy weights reaching the workers."""

from __future__ import annotations

import importlib.util

import pytest
import torch
from torch import nn

from pg_modules.app.config import ConfigError
from pg_modules.app.config.validation import validate
from pg_modules.app.trainers import OffPolicyTrainer, OnPolicyTrainer
from tests.helpers import compose_cfg as compose

TINY = ["eval.interval_frames=0", "eval.episodes=1", "logger.progress_bar=false", "checkpoint.interval_frames=0"]


def logits_layer(actor) -> nn.Linear:
    return [module for module in actor.modules() if isinstance(module, nn.Linear)][-1]


def force_action(trainer, action: int) -> None:
    """Make the categorical actor pick ``action`` with probability ~1, in place."""
    layer = logits_layer(trainer.actor)
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.fill_(-20.0)
        layer.bias[action] = 20.0


@pytest.mark.parametrize("kind", ["multi_sync", "multi_async"])
def test_workers_act_with_the_trainers_latest_weights(tmp_path, kind):
    cfg = compose("algo=a2c", f"collector={kind}", "env.num_envs=2", "collector.steps_per_env=4", *TINY)
    validate(cfg)
    trainer = OnPolicyTrainer(cfg, tmp_path)
    try:
        batches = iter(trainer.collector)
        batch = next(batches)
        workers = 2 if kind == "multi_sync" else 1
        assert batch.batch_size == torch.Size([2 * workers, 4])  # the workers' envs side by side, time last
        assert trainer.frames_per_batch == 8 * workers

        def acts(batch, action) -> bool:
            taken = batch.get("action")
            return bool((taken.argmax(-1) if taken.ndim == 3 else taken).eq(action).all())

        # an async worker switches mid-rollout and hands over the rollouts it began before an update
        # (how many depends on the machine's load), then only new ones. The checks start from a
        # deterministic policy: the random initial one could act all-0 in a stale batch by chance
        def switch_to(action: int) -> None:
            force_action(trainer, action)
            trainer.collector.update_policy_weights_()
            if kind == "multi_sync":  # the very next batch is collected with the new weights
                assert acts(next(batches), action)
                return
            # the new weights reach the worker by TorchRL's background receiver thread: under load a
            # batch of the new policy may still be followed by one of the old (seen in 3 of 4 full-suite
            # runs), so the check is that it acts with the new weights for 3 batches in a row, soon
            run, seen = 0, 0
            while run < 3:
                run = run + 1 if acts(next(batches), action) else 0
                seen += 1
                assert seen < 50, f"the async worker does not act with the new weights for 3 batches in a row after {seen}"

        switch_to(1)
        for _ in range(3 if kind == "multi_async" else 0):  # past any stale rollout of the random policy
            next(batches)
        assert acts(next(batches), 1)
        for action in (0, 1, 0):
            switch_to(action)
            if kind == "multi_sync":
                assert acts(next(batches), action) and acts(next(batches), action)  # and the switch stays
    finally:
        trainer.collector.shutdown()


def test_reinforce_whole_episodes_from_two_workers(tmp_path):
    cfg = compose(
        "collector=multi_sync", "total_frames=400", "collector.frames_per_batch=50", "collector.episodes_per_batch=4", *TINY
    )
    validate(cfg)
    result = OnPolicyTrainer(cfg, tmp_path).train()
    assert result["frames"] >= 400 and result["updates"] >= 1
    assert result["eval_reward"] is not None


def test_ddpg_fills_its_buffer_from_two_workers(tmp_path):
    cfg = compose(
        "algo=ddpg",
        "env=pendulum",
        "collector=multi_sync",
        "total_frames=300",
        "algo.init_random_frames=100",
        "algo.learning_starts=100",
        "algo.batch_size=32",
        *TINY,
    )
    validate(cfg)
    trainer = OffPolicyTrainer(cfg, tmp_path)
    result = trainer.train()
    assert result["frames"] >= 300 and result["updates"] > 0
    assert len(trainer.buffer) == result["frames"]


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["collector=multi_sync", "collector.workers=0"], "collector.workers = 0: must be an integer >= 1"),
        (
            ["collector=multi_async", "algo=a2c", "env=inverted_pendulum", "env.normalize_observations=true"],
            "env.normalize_observations = True: collector=multi_async runs the envs in worker processes",
        ),
        (["collector.kind=threads"], "collector.kind = 'threads': must be one of single, multi_sync, multi_async, ray"),
    ],
)
def test_bad_collector_configs_fail_in_one_line(overrides, message):
    with pytest.raises(ConfigError, match="^" + message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        validate(compose(*overrides))


def test_ray_collector_without_ray_names_the_package(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # an import of ray fails
    with pytest.raises(
        ConfigError, match=r"^collector=ray needs ray, which does not import \(.*\): pip install \"ray\[default\]\"$"
    ):
        validate(compose("collector=ray"))


@pytest.mark.slow
@pytest.mark.ray  # .ci/run runs these in a venv with the ray extra
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (the ray extra)")
def test_ray_collector_trains(tmp_path):  # a local Ray: ~40 s to start
    cfg = compose("algo=a2c", "collector=ray", "total_frames=400", *TINY)
    result = OnPolicyTrainer(cfg, tmp_path).train()
    assert result["frames"] >= 400 and result["updates"] > 0


def test_ppo_minibatches_may_span_every_workers_rollout():
    validate(
        compose("algo=ppo", "collector=multi_sync", "env.num_envs=4", "collector.steps_per_env=32", "algo.minibatch_size=256")
    )
    with pytest.raises(ConfigError, match=r"x collector.workers = 256"):
        validate(
            compose("algo=ppo", "collector=multi_sync", "env.num_envs=4", "collector.steps_per_env=32", "algo.minibatch_size=512")
        )

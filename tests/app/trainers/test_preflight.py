"""Inputs only the built env can show to be wrong (its spaces against the head and network, sizes
against the machine's memory), divergence, and checkpoints with NaN weights: each ends in one line
from ``train.run`` with its exit code, before anything is written to the run folder."""

from __future__ import annotations

import pytest
import torch

from pg_modules.app import train
from pg_modules.app.trainers import OnPolicyTrainer
from tests.helpers import compose_cfg

TINY = [
    "total_frames=400",
    "eval.interval_frames=0",
    "eval.episodes=1",
    "eval.max_steps=20",
    "collector.episodes_per_batch=2",
    "env.num_envs=2",
    "logger.progress_bar=false",
]

#: (overrides, the start of the one line, a fragment it holds)
ENV_CASES = [
    (["env.id=Pendulum-v1"], "config error: env.id = 'Pendulum-v1': has continuous actions", "head=gaussian"),
    (["env.id=FrozenLake-v1"], "config error: env.id = 'FrozenLake-v1': observes torch.int64 values", "Box observations"),
    (["env.id=Blackjack-v1"], "config error: env.id = 'Blackjack-v1': observation: gymnasium space Tuple", "not supported"),
    (
        ["env=atari", "env.height=1", "env.width=1", "env.num_envs=1"],
        "config error: network.name = 'nature_cnn': cannot take env.game=Pong's observations of shape (4, 1, 1)",
        "Kernel size",
    ),
    (["network.hidden=[100000,100000]"], "config error: network.hidden = [100000, 100000]: the networks need about", "GB free"),
    (
        ["algo=ddpg", "env=pendulum", "algo.buffer_size=100000000000", "algo.learning_starts=10"],
        "config error: algo.buffer_size = 100000000000: the replay buffer needs about",
        "algo.buffer_storage=disk",
    ),
]


@pytest.mark.parametrize("overrides, start, fragment", ENV_CASES, ids=[" ".join(case[0]) for case in ENV_CASES])
def test_an_env_the_config_does_not_fit_is_one_line_before_any_write(overrides, start, fragment, tmp_path):
    with pytest.raises(train.RunFailed) as error:
        train.run(compose_cfg(*TINY, *overrides), str(tmp_path))
    message = str(error.value)
    assert error.value.exit_code == 2 and "\n" not in message
    assert message.startswith(start) and fragment in message, message
    assert list(tmp_path.iterdir()) == []


def test_parameters_growing_by_orders_of_magnitude_stop_the_run_and_save_nothing(tmp_path):
    with pytest.raises(train.RunFailed) as error:
        train.run(compose_cfg(*TINY, "optim.lr=1e10", "checkpoint.interval_frames=100"), str(tmp_path))
    message = str(error.value)
    assert error.value.exit_code == 1 and "\n" not in message, message
    assert message.startswith("training stopped: diverging parameters after update 1 at frame "), message
    assert "over 10000x (optim.lr = 1e+10 too large?); nothing was saved" in message
    assert not list(tmp_path.glob("checkpoint*.pt"))


def test_an_ordinary_run_is_not_taken_for_diverging(tmp_path):
    result = train.run(compose_cfg(*TINY, "algo=a2c", "optim.lr=0.01"), str(tmp_path))
    assert result["frames"] >= 400


def test_resuming_a_checkpoint_with_nan_weights_is_one_line_and_changes_nothing(tmp_path):
    run = tmp_path / "run"
    OnPolicyTrainer(compose_cfg(*TINY), run).train()
    checkpoint = run / "checkpoint.pt"
    state = torch.load(checkpoint, weights_only=False)
    name = next(k for k, v in state["loss"].items() if torch.is_tensor(v) and v.is_floating_point())
    state["loss"][name].view(-1)[0] = float("nan")
    torch.save(state, checkpoint)
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    with pytest.raises(train.RunFailed) as error:
        train.run(compose_cfg(*TINY, f"resume={run}", "total_frames=800"), str(run))
    message = str(error.value)
    assert error.value.exit_code == 2 and "\n" not in message
    assert message.startswith(
        f"config error: resume = '{run}': non-finite parameter in the checkpoint {checkpoint}: {name} is NaN"
    )
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before

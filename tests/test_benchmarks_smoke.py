"""Smoke tests of the benchmarks: the REINFORCE Pong vs 2016 comparison (benchmarks/karpathy_pg_pong.py,
benchmarks/reinforce_pong_vs_2016.py), and the scripts that import our benchmarks package run from a checkout."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from benchmarks import karpathy_pg_pong as kp
from benchmarks import reinforce_pong_vs_2016 as cmp
from benchmarks.a2c_cartpole_sb3 import run_ours, timed
from benchmarks.reinforce_pong_throughput import bare_loop_rate
from pg_modules.envs.pong import KarpathyPreprocess


def test_prepro_matches_karpathy_code_and_transform():
    rng = np.random.default_rng(0)
    frame = rng.choice(np.array([0, 144, 109, 236, 92, 17], dtype=np.uint8), size=(210, 160, 3))
    # the 2016 code, verbatim (it edits a view of the frame in place)
    I = frame.copy()[35:195]  # noqa: E741
    I = I[::2, ::2, 0]  # noqa: E741
    I[I == 144] = 0
    I[I == 109] = 0
    I[I != 0] = 1
    expected = I.astype(np.float64).ravel()
    np.testing.assert_array_equal(kp.prepro(frame), expected)
    ours = KarpathyPreprocess()(TensorDict(observation=torch.from_numpy(frame)[None], batch_size=[1]))["observation"]
    np.testing.assert_array_equal(ours.reshape(-1).numpy(), expected)


def test_bare_loop_collects_and_updates():
    """REINFORCE Pong's bare loop (the limit of reinforce_pong_throughput.py) steps the env and
    makes updates: short games (100 agent steps), one episode per batch, bfloat16 autocast. The
    timed stretch goes on until its 2 updates, however slow the machine (1 s of it made only 1),
    so returning at all means the games ended and the updates ran."""
    rate, updates = bare_loop_rate(2, 1.0, 1, True, episodes_per_batch=1, max_episode_frames=400, min_updates=2)
    assert rate > 0 and updates >= 2


def test_timed_adds_each_calls_wall_time_and_keeps_its_result():
    class Work:
        def run(self, seconds):
            start = time.perf_counter()
            while time.perf_counter() - start < seconds:
                pass
            return seconds

    work, spent = Work(), [0.0]
    timed(work, "run", spent)
    assert work.run(0.02) == 0.02 and work.run(0.01) == 0.01
    assert 0.03 <= spent[0] < 0.5


def test_a2c_cartpole_benchmark_splits_our_iterations_into_collection_and_update():
    """a2c_cartpole_sb3.py's split of our side on a real 160-frame run (4 updates): the wrapped
    ``_update`` was timed, and it took part of each iteration, not all of it."""
    _, _, _, (collection_ms, update_ms) = run_ours(0, 160, "1", ["eval.episodes=1"])
    assert update_ms > 0 and collection_ms > 0


def test_discount_rewards_resets_at_each_point():
    r = np.array([0.0, 0.0, 1.0, 0.0, -1.0])
    g = 0.99
    np.testing.assert_allclose(kp.discount_rewards(r, g), [g * g, g, 1.0, -g, -1.0])


def test_policy_backward_is_the_gradient_of_the_logits():
    rng = np.random.RandomState(0)
    model = kp.init_model(rng)
    x = rng.randn(3, kp.D)
    w = rng.randn(3)  # d objective / d logit of each step

    def objective(m):
        h = np.maximum(x @ m["W1"].T, 0)
        return float(w @ (h @ m["W2"]))

    eph = np.vstack([kp.policy_forward(model, xi)[1] for xi in x])
    grad = kp.policy_backward(model, x, eph, w[:, None])
    for key, index in (("W2", (5,)), ("W1", (7, 123))):
        nudged = {k: v.copy() for k, v in model.items()}
        nudged[key][index] += 1e-6
        numeric = (objective(nudged) - objective(model)) / 1e-6
        assert grad[key][index] == pytest.approx(numeric, rel=1e-4, abs=1e-8)


def test_karpathy_script_logs_a_row_per_episode(tmp_path):
    out = tmp_path / "log.csv"
    result = kp.train(minutes=5, seed=0, out=out, max_episodes=1, quiet=True)
    lines = out.read_text().splitlines()
    assert lines[0] == ",".join(kp.COLUMNS)
    assert len(lines) == 2 and result["episodes"] == 1
    wall, episodes, steps, reward, running = (float(v) for v in lines[1].split(","))
    assert episodes == 1 and steps == result["agent_steps"] > 500
    assert -21 <= reward <= 21 and running == reward


def test_comparison_plot_and_table_with_runs_of_unequal_length(tmp_path):
    scalars = tmp_path / "ours" / "logs" / "scalars" / "train"
    scalars.mkdir(parents=True)
    frames = np.arange(1, 41) * 30_000  # 40 updates over 20 minutes
    np.savetxt(scalars / "wall_time.csv", np.c_[frames, np.arange(1, 41) * 30.0], delimiter=",", fmt="%g")
    np.savetxt(scalars / "running_reward.csv", np.c_[frames, np.linspace(-21, -15, 40)], delimiter=",", fmt="%.9f")
    with open(scalars / "running_reward.csv", "a") as f:
        f.write("1230")  # a killed run's partial last line
    numpy_log = tmp_path / "karpathy.csv"
    rows = [(60.0 * i, i, 1000 * i, -21, -21 + 0.01 * i) for i in range(1, 27)]  # 26 minutes
    numpy_log.write_text(",".join(kp.COLUMNS) + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows))

    png = tmp_path / "docs" / "cmp.png"
    cmp.main(["--ours", str(tmp_path / "ours"), "--numpy", str(numpy_log), "--png", str(png), "--note", "test"])
    assert png.stat().st_size > 0
    ours, numpy_run = cmp.read_ours(tmp_path / "ours"), cmp.read_numpy(numpy_log)
    assert cmp.value_at(ours, 25 * 60) is None  # past the end of the 20-minute run
    assert cmp.value_at(ours, 10 * 60) == pytest.approx(np.linspace(-21, -15, 40)[19])
    assert cmp.value_at(numpy_run, 25 * 60) == pytest.approx(-21 + 0.25)
    assert cmp.steps_per_second(ours) == pytest.approx(1000.0)


_BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
#: the scripts that import our own ``benchmarks`` package (TorchRL's wheel installs a top-level
#: ``benchmarks`` namespace package too, which a script run from a checkout must not pick up)
_IMPORTING_BENCHMARKS = sorted(
    path.name for path in _BENCHMARKS.glob("*.py") if re.search(r"^\s*from benchmarks[ .]", path.read_text(), re.M)
)


def test_the_scripts_that_import_our_benchmarks_package_are_found():
    """(An empty list would leave the parametrized test below with nothing to run.)"""
    assert {"atari_sb3.py", "pong_pipeline.py", "collection_threads.py"} <= set(_IMPORTING_BENCHMARKS)


@pytest.mark.parametrize("script", _IMPORTING_BENCHMARKS)
def test_benchmark_script_runs_from_a_checkout(script, tmp_path):
    """``python benchmarks/<script> --help`` from another folder: the script finds our package."""
    done = subprocess.run(
        [sys.executable, str(_BENCHMARKS / script), "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "usage:" in done.stdout

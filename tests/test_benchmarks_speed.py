"""Smoke tests of the speed benchmarks' own parts: ddpg_speed's bare loop in each precision and
its precision choice, the precision line the benchmarks read from a run's log, and the
checkpoints ppo_pong_reeval.py finds."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from benchmarks import ddpg_speed, logged_precision, logged_threads, ppo_pong_reeval
from pg_modules.app.process_settings import SETTING_VARIABLES, SPIN_COUNT

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_ddpg_bare_loop_runs_in_each_precision(dtype):
    wall, cpu = ddpg_speed.bare(steps=40, warmup=30, seed=0, adam="default", dtype=dtype)
    assert wall > 0 and cpu > 0


def test_ddpg_speed_resolves_precision_as_a_run_does():
    assert ddpg_speed.run_precision("float32").dtype == torch.float32
    assert ddpg_speed.run_precision("bfloat16").dtype == torch.bfloat16
    assert ddpg_speed.run_precision("auto").note.startswith("precision=auto: ")


def test_logged_precision_and_threads_read_a_train_py_run(tmp_path):
    run = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "train.py"), "total_frames=64", "precision=float32", "threads=2", "eval.interval_frames=0"]
    cmd += ["eval.episodes=1", "eval.max_steps=5", "logger.progress_bar=false", f"hydra.run.dir={run}"]
    env = {k: v for k, v in os.environ.items() if k not in SETTING_VARIABLES}  # train.py's own settings
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT, env=env)
    assert logged_precision(run) == "precision=float32"
    kept = "malloc: freed memory kept (mmap threshold 32 MiB, trim threshold 1024 MiB)"
    assert logged_threads(run) == (2, f"threads=2; OpenMP wait: GOMP_SPINCOUNT={SPIN_COUNT}; {kept}")
    (run / "train.log").write_text("no machine line here\n")
    assert logged_precision(run) == "precision not logged"
    with pytest.raises(ValueError, match="no machine line"):
        logged_threads(run)


def test_reeval_finds_the_kept_checkpoints_oldest_first(tmp_path):
    for name in ("checkpoint-2100224.pt", "checkpoint-300.pt", "checkpoint.pt", "checkpoint-x.pt", "other-5.pt"):
        (tmp_path / name).write_bytes(b"")
    assert [steps for steps, _ in ppo_pong_reeval.checkpoints(tmp_path)] == [300, 2100224]

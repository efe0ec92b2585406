"""Sweeps (pg_modules.sweeps): every job's outcome recorded, failed jobs never stop the others,
parallel jobs pinned to their own cores, and the launchers and sweepers the README offers
(joblib, submitit_local, Ray, Optuna; SLURM composed only).

Each sweep here runs the real ``train.py`` on CartPole with a budget of one batch.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import threading
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml
from omegaconf import OmegaConf

from pg_modules.sweeps import SUMMARY_FIELDS, SweepSummary, append_row, core_share, read_status, read_summary, write_status

ROOT = Path(__file__).resolve().parents[1]
TINY = [
    "total_frames=300",
    "collector.frames_per_batch=100",
    "collector.episodes_per_batch=2",
    "eval.interval_frames=0",
    "eval.episodes=1",
    "eval.max_steps=50",
    "logger.progress_bar=false",
    "checkpoint.interval_frames=0",
]


def sweep(tmp_path: Path, *overrides: str, timeout: int = 300) -> tuple[subprocess.CompletedProcess, Path]:
    folder = tmp_path / "sweep"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0"}
    done = subprocess.run(
        [sys.executable, "train.py", "-m", *overrides, *TINY, f"hydra.sweep.dir={folder}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )
    return done, folder


def summary(folder: Path) -> dict[str, dict]:
    rows = read_summary(folder / "sweep_summary.csv")
    return {row["overrides"]: row for row in rows}


def needs(module: str):
    return pytest.mark.skipif(importlib.util.find_spec(module) is None, reason=f"{module} is not installed")


# ------------------------------------------------------------------ units
def test_core_share_splits_the_cores_between_slots():
    assert core_share([0, 1], 2, 0) == [0] and core_share([0, 1], 2, 1) == [1]
    assert [core_share(list(range(8)), 3, slot) for slot in range(3)] == [[0, 1, 2], [3, 4], [5, 6, 7]]
    assert [core_share([4, 5], 4, slot) for slot in range(4)] == [[4], [5], [4], [5]]  # more slots than cores: shared
    assert core_share([3, 1, 2, 0], 1, 0) == [0, 1, 2, 3]


def test_status_round_trip_and_nan_result(tmp_path):
    write_status(tmp_path, "completed", result=float("nan"))
    assert read_status(tmp_path) == {"status": "completed", "result": None, "error": None, "exit_code": 0}
    assert read_status(tmp_path / "missing") is None
    (tmp_path / "status.json").write_text("{not json")
    assert read_status(tmp_path) is None


def test_append_row_from_parallel_writers_keeps_every_row(tmp_path):
    path = tmp_path / "summary.csv"

    def write(start):
        for job in range(start, start + 50):
            append_row(path, {field: job for field in SUMMARY_FIELDS})

    threads = [threading.Thread(target=write, args=(start,)) for start in (0, 50, 100)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    rows = read_summary(path)
    assert sorted(int(row["job"]) for row in rows) == list(range(150))  # one header, no torn rows


def test_summary_records_a_job_that_raised(tmp_path):
    config = OmegaConf.create(
        {
            "hydra": {
                "mode": "RunMode.MULTIRUN",
                "runtime": {"output_dir": str(tmp_path / "0_x")},
                "job": {"num": 0},
                "overrides": {"task": ["seed=3"]},
                "sweep": {"dir": str(tmp_path)},
            }
        }
    )
    job_return = SimpleNamespace(status="JobStatus.FAILED", _return_value=KeyError("boom"))
    SweepSummary().on_job_end(config, job_return)
    (row,) = read_summary(tmp_path / "sweep_summary.csv")
    assert row["status"] == "failed" and row["error"] == "KeyError: 'boom'" and row["overrides"] == "seed=3"


# ------------------------------------------------------------------ real sweeps
def test_failed_job_is_recorded_and_the_others_finish(tmp_path):
    # job 0 fails validation (exit 2 as a single run), job 1 goes on and completes
    done, folder = sweep(tmp_path, "optim.lr=inf,0.01")
    assert done.returncode == 1, done.stderr[-2000:]
    rows = summary(folder)
    failed = next(row for key, row in rows.items() if "optim.lr=inf" in key)
    completed = next(row for key, row in rows.items() if "optim.lr=0.01" in key)
    assert failed["status"] == "failed" and "optim.lr = inf: must be a finite number > 0.0" in failed["error"]
    assert completed["status"] == "completed" and float(completed["result"]) > 0
    assert read_status(completed["run_dir"])["status"] == "completed"
    assert read_status(failed["run_dir"])["exit_code"] == 2
    # the last lines name the failed job, one line, no traceback
    assert "sweep: job 0 (optim.lr=inf" in done.stderr and "Traceback" not in done.stderr


def test_single_run_keeps_its_exit_code_and_one_line(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        [sys.executable, "train.py", "optim.lr=inf", f"hydra.run.dir={tmp_path}/run", *TINY],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == ["config error: optim.lr = inf: must be a finite number > 0.0"]
    assert read_status(tmp_path / "run")["status"] == "failed"


@needs("hydra_plugins.hydra_joblib_launcher")
@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs 2 cores")
def test_joblib_jobs_run_pinned_to_their_own_cores(tmp_path):
    done, folder = sweep(tmp_path, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "seed=0,1")
    assert done.returncode == 0, done.stderr[-2000:]
    rows = summary(folder)
    assert [row["status"] for row in rows.values()] == ["completed", "completed"]
    pinned = set()
    for row in rows.values():
        log = (Path(row["run_dir"]) / "train.log").read_text()
        line = next(line for line in log.splitlines() if "pinned to cores" in line)
        pinned.add(line.rsplit("cores ", 1)[1])
    usable = sorted(os.sched_getaffinity(0))
    assert pinned == {str([usable[0]]), str([usable[-1]])} or len(pinned) == 2


@needs("hydra_plugins.hydra_submitit_launcher")
@pytest.mark.slow  # a CLI subprocess run (10-20 s): pytest -m slow, which .ci/run runs
def test_submitit_local_sweep(tmp_path):
    done, folder = sweep(tmp_path, "hydra/launcher=submitit_local", "algo=reinforce,a2c")
    assert done.returncode == 0, done.stderr[-2000:]
    rows = summary(folder)
    assert sorted(key.split()[0] for key in rows) == ["algo=a2c", "algo=reinforce"]
    assert all(row["status"] == "completed" for row in rows.values())
    assert (folder / ".submitit").is_dir()


@needs("hydra_plugins.hydra_submitit_launcher")
def test_slurm_launcher_config_composes():
    done = subprocess.run(
        [sys.executable, "train.py", "hydra/launcher=slurm", "--cfg", "hydra", "--package", "hydra.launcher"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    launcher = yaml.safe_load(done.stdout)  # the node itself, under its "# @package hydra.launcher" line
    assert launcher["_target_"].endswith("submitit_launcher.SlurmLauncher")
    assert launcher["cpus_per_task"] == 2 and launcher["partition"] is None


@needs("hydra_plugins.hydra_optuna_sweeper")
def test_optuna_example_maximises_the_final_evaluation(tmp_path):
    done, folder = sweep(
        tmp_path,
        "+experiment=ppo_optuna",
        "hydra.sweeper.n_trials=2",
        "env.num_envs=2",
        "collector.steps_per_env=64",
        "algo.minibatch_size=64",
        "algo.epochs=1",
        "total_frames=128",
    )
    assert done.returncode == 0, done.stderr[-2000:]
    results = yaml.safe_load((folder / "optimization_results.yaml").read_text())
    rows = read_summary(folder / "sweep_summary.csv")
    assert len(rows) == 2 and all(row["status"] == "completed" for row in rows)
    assert results["best_value"] == max(float(row["result"]) for row in rows)
    assert set(results["best_params"]) == {"optim.lr", "algo.entropy_coeff"}


@pytest.mark.ray  # .ci/run runs these in a venv with the ray extra
@needs("hydra_plugins.hydra_ray_launcher")
def test_ray_launcher_local(tmp_path):
    done, folder = sweep(tmp_path, "hydra/launcher=ray", "+hydra.launcher.ray.init.num_cpus=1", "seed=0,1")
    assert done.returncode == 0, done.stderr[-2000:]
    assert [row["status"] for row in summary(folder).values()] == ["completed", "completed"]


def test_a_launcher_without_its_package_is_one_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "joblib", None)
    config = OmegaConf.create(
        {
            "hydra": {
                "sweep": {"dir": str(tmp_path)},
                "launcher": {"_target_": "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"},
            }
        }
    )
    with pytest.raises(SystemExit) as exit_info:
        SweepSummary().on_multirun_start(config)
    assert exit_info.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "config error: hydra/launcher=JoblibLauncher needs joblib, which does not import "
        '(import of joblib halted; None in sys.modules): pip install -e ".[sweeps]"'
    ]


def test_a_second_sweep_into_the_same_folder_counts_only_its_own_jobs(tmp_path):
    append_row(
        tmp_path / "sweep_summary.csv",
        {"job": 0, "overrides": "seed=0", "status": "failed", "result": "", "error": "old", "run_dir": "x"},
    )
    config = OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}, "launcher": {"_target_": "basic"}}})
    SweepSummary().on_multirun_start(config)
    assert not (tmp_path / "sweep_summary.csv").exists()
    assert read_summary(tmp_path / "sweep_summary.1.csv")[0]["error"] == "old"
    SweepSummary().on_multirun_end(config)  # no rows of its own: nothing failed, no exit

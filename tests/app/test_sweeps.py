"""Sweeps (pg_modules.app.sweeps): every job's outcome recorded, failed jobs never stop the others,
parallel jobs pinned to their own cores, and the launchers and sweepers the README offers
(joblib, submitit_local, Ray, Optuna; SLURM composed only).

Each sweep here runs the real ``train.py`` on CartPole with a budget of one batch.
"""

from __future__ import annotations

import csv
import importlib.util
import os
import pickle
import shlex
import subprocess
import sys
import threading
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml
from omegaconf import OmegaConf

from pg_modules.app import report
from pg_modules.app.job_cores import core_share
from pg_modules.app.sweeps import (
    SUMMARY_FIELDS,
    SweepSummary,
    append_row,
    latest_rows,
    read_status,
    read_summary,
    record_job,
    resume_command,
    resume_override,
    write_status,
)

ROOT = Path(__file__).resolve().parents[2]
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
    # job 0 fails in training (its lr blows the parameters up: exit 1 as a single run; a bad value
    # such as optim.lr=inf now stops the whole sweep before it starts), job 1 goes on and completes
    done, folder = sweep(tmp_path, "optim.lr=1e30,0.01")
    assert done.returncode == 1, done.stderr[-2000:]
    rows = summary(folder)
    failed = next(row for key, row in rows.items() if "optim.lr=1e+30" in key)
    completed = next(row for key, row in rows.items() if "optim.lr=0.01" in key)
    assert failed["status"] == "failed" and failed["error"].startswith("training stopped: ")
    assert completed["status"] == "completed" and float(completed["result"]) > 0
    assert read_status(completed["run_dir"])["status"] == "completed"
    assert read_status(failed["run_dir"])["exit_code"] == 1
    # the last lines name the failed job, one line, no traceback
    assert "sweep: job 0 (optim.lr=1e+30" in done.stderr and "Traceback" not in done.stderr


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
    assert not (tmp_path / "run").exists()  # refused before Hydra made the run folder


@pytest.mark.slow  # over 15 s (the default run stays under 6 minutes on 2 cores)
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
    before = (tmp_path / "sweep_summary.csv").read_bytes()
    config = OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}, "launcher": {"_target_": "basic"}}})
    callback = SweepSummary()
    callback.on_multirun_start(config)
    assert callback.invocation == 2 and (tmp_path / "sweep_summary.csv").read_bytes() == before  # kept, not moved
    callback.on_multirun_end(config)  # no rows of its own: nothing failed, no exit


# ------------------------------------------------------------------ a sweep run again into its folder
LEGACY = "job,overrides,status,result,error,run_dir\n"  # a summary from before the invocation column


def _job_config(sweep_dir: Path, run_dir: Path, num: int, *task: str, mode: str = "RunMode.MULTIRUN"):
    return OmegaConf.create(
        {
            "hydra": {
                "mode": mode,
                "runtime": {"output_dir": str(run_dir)},
                "job": {"num": num},
                "overrides": {"task": list(task)},
                "sweep": {"dir": str(sweep_dir)},
                "launcher": {"_target_": "basic"},
            }
        }
    )


def test_a_rerun_appends_and_a_job_counts_at_its_latest_outcome(tmp_path, capsys):
    """Fast: the first invocation (an old summary without ``invocation``) completed job 0 and
    failed job 1; in the second, job 0 is refused (its folder holds that run) and job 2 fails."""
    done, old, new = (tmp_path / name for name in ("0_seed=0", "1_seed=1", "2_seed=2"))
    write_status(done, "completed", result=42.0)
    status_before = (done / "status.json").read_bytes()
    summary_path = tmp_path / "sweep_summary.csv"
    first = LEGACY + f"0,seed=0,completed,42.0,,{done}\n1,seed=1,failed,,boom,{old}\n"
    summary_path.write_text(first)
    callback = SweepSummary()
    callback.on_multirun_start(_job_config(tmp_path, done, 0))
    assert callback.invocation == 2 and summary_path.read_text() == first
    callback = pickle.loads(pickle.dumps(callback))  # as a launcher hands it to its workers
    # job 0 refused: train.py records a failure and leaves the folder's status.json alone
    record_job(
        "failed", error=f"config error: run folder {done} already holds a run's logs: continue it with resume={done}", exit_code=2
    )
    callback.on_job_end(_job_config(tmp_path, done, 0, "seed=0"), None)
    write_status(new, "failed", error="training stopped: nan", exit_code=1)
    record_job("failed", error="training stopped: nan", exit_code=1)
    callback.on_job_end(_job_config(tmp_path, new, 2, "seed=2"), None)

    rows = read_summary(summary_path)
    assert [(row["job"], row["status"], row["invocation"]) for row in rows] == [
        ("0", "completed", "1"),
        ("1", "failed", "1"),
        ("0", "completed", "2"),
        ("2", "failed", "2"),
    ]
    assert rows[2]["result"] == "42.0" and rows[2]["error"] == "" and (done / "status.json").read_bytes() == status_before
    with open(summary_path, newline="") as file:  # the old rows' values as they were, the new column added
        assert list(csv.reader(file))[:3] == [
            list(SUMMARY_FIELDS),
            ["0", "seed=0", "completed", "42.0", "", str(done), ""],
            ["1", "seed=1", "failed", "", "boom", str(old), ""],
        ]
    assert {row["job"]: row["status"] for row in latest_rows(rows).values()} == {"0": "completed", "1": "failed", "2": "failed"}
    # this invocation's own jobs make the exit code: job 2 failed, job 1's failure was the first invocation's
    with pytest.raises(SystemExit) as exit_info:
        callback.on_multirun_end(_job_config(tmp_path, done, 0))
    assert exit_info.value.code == 1
    assert capsys.readouterr().err.splitlines() == ["sweep: job 2 (seed=2) failed: training stopped: nan"]


def test_a_resume_of_a_sweep_job_as_a_single_run_appends_its_outcome(tmp_path):
    run_dir, other = tmp_path / "0_seed=0", tmp_path.parent / f"{tmp_path.name}_elsewhere"
    (tmp_path / "sweep_summary.csv").write_text(LEGACY + f"0,seed=0,interrupted,,SIGINT,{run_dir}\n")
    write_status(run_dir, "completed", result=7.0)
    record_job("completed", result=7.0)
    SweepSummary().on_job_end(_job_config(tmp_path, run_dir, 0, "seed=0", f"resume={run_dir}", mode="RunMode.RUN"), None)
    rows = read_summary(tmp_path / "sweep_summary.csv")
    assert [(row["status"], row["invocation"], row["run_dir"]) for row in rows] == [
        ("interrupted", "1", str(run_dir)),
        ("completed", "2", str(run_dir)),
    ]
    # a single run outside a sweep's folder writes no summary
    SweepSummary().on_job_end(_job_config(other, other / "run", 0, mode="RunMode.RUN"), None)
    assert not (other / "sweep_summary.csv").exists()


@pytest.mark.parametrize(
    "garbage",
    [b"\x00" * 64, bytes(range(256)), b"{not json", b"[1, 2]", b'"completed"', b"null", b'{"status": "weird"}', b"{}"],
)
def test_read_status_of_garbage_is_none(tmp_path, garbage):
    (tmp_path / "status.json").write_bytes(garbage)
    assert read_status(tmp_path) is None
    assert (tmp_path / "status.json").read_bytes() == garbage


@pytest.mark.parametrize(
    "path",
    [
        "multirun/2026-12-21/10-00-00/0_algo=a2c,seed=0",
        "/tmp/a b/3_env=pong,optim.lr=0.001",
        "/tmp/it's/0_x=[1,2]",
        "/tmp/$HOME/`x`/0_a=b",
        "/tmp/back\\slash'/0",
    ],
)
def test_the_printed_resume_override_parses_in_bash_and_hydra(path):
    from hydra.core.override_parser.overrides_parser import OverridesParser

    (word,) = shlex.split(resume_override(path))
    override = OverridesParser.create().parse_override(word)
    assert override.key_or_group == "resume" and override.value() == path
    assert resume_override("multirun/x/0_algo=a2c,seed=0") == "resume=\"'multirun/x/0_algo=a2c,seed=0'\""


def test_resume_command_takes_the_runs_overrides(tmp_path):
    run_dir = tmp_path / "1_algo=a2c,seed=1"
    (run_dir / ".hydra").mkdir(parents=True)
    (run_dir / ".hydra" / "overrides.yaml").write_text("- algo=a2c\n- seed=1\n- resume=old\n- env.name='a b'\n")
    words = shlex.split(resume_command(run_dir))
    assert words[words.index("algo=a2c") :] == ["algo=a2c", "seed=1", "env.name='a b'", f"resume='{run_dir}'"]
    assert shlex.split(resume_command(tmp_path / "gone", ["seed=3"]))[-2:] == [
        "seed=3",
        f"resume={tmp_path / 'gone'}",
    ]  # plain: unquoted


@pytest.mark.slow  # three CLI runs (~30 s of CPU): pytest -m slow, which .ci/run runs
def test_a_rerun_sweep_keeps_completed_jobs_and_its_printed_resume_command_resumes(tmp_path):
    """The first invocation completes jobs 0 and 1, then job 1 is made to look interrupted (as
    SIGTERM leaves it: a checkpoint, ``status.json`` "interrupted", no summary row); the second,
    with one more job, keeps job 0 completed, reports job 1 interrupted with the command that
    resumes it, and fails job 2; that command, pasted into bash, finishes job 1."""
    algo = ["algo=a2c"]  # (a resume of this tiny REINFORCE run is refused today: its checkpoint's running mean is NaN)
    done, folder = sweep(tmp_path, *algo, "optim.lr=0.01,0.02")
    assert done.returncode == 0, done.stderr[-2000:]
    rows = read_summary(folder / "sweep_summary.csv")
    job0, job1 = (Path(row["run_dir"]) for row in rows)
    message = f"SIGTERM: interrupted at frame 312: checkpoint saved in {job1}; resume={job1} continues"
    write_status(job1, "interrupted", error=message, exit_code=143)
    with open(folder / "sweep_summary.csv", "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=SUMMARY_FIELDS)
        writer.writeheader()
        writer.writerow(rows[0])
    summary_before = (folder / "sweep_summary.csv").read_bytes()
    kept = {path: path.read_bytes() for path in (job0 / "status.json", job0 / "checkpoint.pt", *job0.glob("logs/**/*.csv"))}

    done, folder = sweep(tmp_path, *algo, "optim.lr=0.01,0.02,1e30")
    assert done.returncode == 1, done.stderr[-2000:]
    assert (folder / "sweep_summary.csv").read_bytes().startswith(summary_before)  # appended
    assert all(path.read_bytes() == data for path, data in kept.items())
    rows = read_summary(folder / "sweep_summary.csv")
    assert [(row["job"], row["status"], row["invocation"]) for row in rows] == [
        ("0", "completed", "1"),
        ("0", "completed", "2"),
        ("1", "interrupted", "2"),
        ("2", "failed", "2"),
    ]
    lines = [line for line in done.stderr.splitlines() if line.startswith("sweep: ")]
    assert len(lines) == 3 and lines[0].startswith("sweep: job 1 (") and lines[2].startswith("sweep: job 2 ("), lines
    assert lines[0].endswith(" interrupted: " + message.replace(f"resume={job1}", resume_override(job1)))
    overrides = yaml.safe_load((job1 / ".hydra" / "overrides.yaml").read_text())
    printed = lines[1].removeprefix("sweep: resume job 1: ")
    assert printed == " ".join(["python train.py", *map(shlex.quote, overrides), resume_override(job1)])
    statuses = {run.path.name[0]: run.failed for run in report.load_runs(folder)}
    assert statuses == {"0": False, "1": True, "2": True}

    # pasted into bash (which splits it), the command resumes job 1 in its folder
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0"}
    resumed = subprocess.run(
        ["bash", "-c", printed.replace("python ", f"{shlex.quote(sys.executable)} ", 1)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert read_status(job1)["status"] == "completed"
    assert [(row["job"], row["status"]) for row in read_summary(folder / "sweep_summary.csv")][-1] == ("1", "completed")
    assert {run.path.name[0]: run.failed for run in report.load_runs(folder)} == {"0": False, "1": False, "2": True}

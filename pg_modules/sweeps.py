"""Sweeps: each job's outcome on record, a summary of the sweep, and parallel jobs pinned to cores.

* Every run folder gets a ``status.json`` (:func:`write_status`): ``{"status": "completed" |
  "failed", "result": <final evaluation or null>, "error": <one line or null>, "exit_code": ...}``.
* :class:`SweepSummary`, a Hydra callback (``conf/config.yaml`` registers it), appends one row
  per finished job to ``<sweep dir>/sweep_summary.csv`` (``job,overrides,status,result,error,run_dir``)
  as each job ends, so the file is whole even if the sweep is killed, and at the end of a
  sweep logs how many jobs failed and exits 1 when any did. A failed job does not stop the
  others: ``train.py`` returns NaN for it in a sweep (the Optuna sweeper records NaN as a failed
  trial) instead of exiting.
* :func:`pin_job_cores`: under a parallel launcher (``hydra/launcher=joblib``), each running job
  claims one of ``n_jobs`` slots (a lock file held for the job's life) and is pinned to that
  slot's share of the usable cores, torch threads included; the ALE's native threads follow
  the pinning (``env.num_threads=0``: one per usable core).

Example:
    >>> import tempfile
    >>> folder = tempfile.mkdtemp()
    >>> write_status(folder, "failed", error="config error: optim.lr = inf: must be ...", exit_code=2)["status"]
    'failed'
    >>> read_status(folder)["exit_code"]
    2
    >>> core_share([0, 1, 2, 3], slots=2, slot=1)
    [2, 3]
"""

from __future__ import annotations

import csv
import fcntl
import json
import logging
import math
import os
import sys
from pathlib import Path
from typing import IO, Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from pg_modules.utils import atomic_write_text, missing_package

__all__ = [
    "SweepSummary",
    "write_status",
    "read_status",
    "record_job",
    "pin_job_cores",
    "core_share",
    "release_job_cores",
    "SUMMARY_FIELDS",
]

log = logging.getLogger("pg_modules")

STATUS_FILE = "status.json"
SUMMARY_FILE = "sweep_summary.csv"
SUMMARY_FIELDS = ("job", "overrides", "status", "result", "error", "run_dir")
#: (launcher plugin, the package it runs on, our extra that installs it)
LAUNCHER_PACKAGES = (
    ("hydra_plugins.hydra_joblib_launcher", "joblib", "sweeps"),
    ("hydra_plugins.hydra_submitit_launcher", "submitit", "sweeps"),
    ("hydra_plugins.hydra_ray_launcher", "ray", "ray"),
)
#: launchers whose jobs run side by side on this machine, and the config key of their parallelism
PARALLEL_LAUNCHERS = {"hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher": "n_jobs"}


def write_status(
    run_dir: str | Path, status: str, *, result: float | None = None, error: str | None = None, exit_code: int = 0
) -> dict:
    """Write ``<run_dir>/status.json`` (atomically) and return what it holds."""
    record = {"status": status, "result": _number(result), "error": error, "exit_code": exit_code}
    path = Path(run_dir) / STATUS_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(record) + "\n")
    return record


_job_outcome: dict | None = None  # what the job that just ran in this process ended with (record_job)


def record_job(status: str, *, result: float | None = None, error: str | None = None, exit_code: int = 0) -> None:
    """The outcome of the job running in this process, for :class:`SweepSummary`'s row (a job
    refused because its folder holds another run leaves that run's ``status.json`` alone)."""
    global _job_outcome
    _job_outcome = {"status": status, "result": _number(result), "error": error, "exit_code": exit_code}


def read_status(run_dir: str | Path) -> dict | None:
    """The ``status.json`` of a run folder, or None when it has none (a run still going, or killed)."""
    path = Path(run_dir) / STATUS_FILE
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _number(value) -> float | None:
    if value is None:
        return None
    value = float(value)
    return None if math.isnan(value) else value


class SweepSummary(Callback):
    """Hydra callback: one ``sweep_summary.csv`` row per finished job, and the sweep's exit code.

    A job's row comes from its ``status.json`` (written by ``train.py``) or, for a job that
    raised (Hydra marks it failed), from the exception; a job killed before it ended has no row.
    """

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        """A launcher whose plugin is installed but whose own package is not: one line, exit 2.
        A summary left by an earlier sweep into the same folder moves to ``sweep_summary.<n>.csv``
        (this sweep's count is its own)."""
        summary = Path(config.hydra.sweep.dir) / SUMMARY_FILE
        if summary.exists():
            n = 1
            while summary.with_name(f"sweep_summary.{n}.csv").exists():
                n += 1
            os.replace(summary, summary.with_name(f"sweep_summary.{n}.csv"))
        target = config.hydra.launcher.get("_target_", "")
        for plugin, module, extra in LAUNCHER_PACKAGES:
            if target.startswith(plugin):
                hint = missing_package(
                    f"hydra/launcher={target.rsplit('.', 1)[-1]}", module, install=f'pip install -e ".[{extra}]"'
                )
                if hint is not None:
                    print(f"config error: {hint}", file=sys.stderr)
                    sys.exit(2)

    def on_job_end(self, config: DictConfig, job_return: Any, **kwargs: Any) -> None:
        hydra_cfg = config.hydra
        if hydra_cfg.mode is None or str(hydra_cfg.mode) != "RunMode.MULTIRUN":
            return
        global _job_outcome
        run_dir = hydra_cfg.runtime.output_dir
        status, _job_outcome = _job_outcome, None
        if status is None:
            status = read_status(run_dir)
        if status is None:  # the job raised before train.py could record it
            failed = str(getattr(job_return, "status", "")) == "JobStatus.FAILED"
            error = getattr(job_return, "_return_value", None)
            status = {
                "status": "failed" if failed else "completed",
                "result": None if failed else _number(_safe_result(job_return)),
                "error": f"{type(error).__name__}: {error}" if failed else None,
            }
        row = {
            "job": hydra_cfg.job.num,
            "overrides": " ".join(hydra_cfg.overrides.task),
            "status": status["status"],
            "result": "" if status.get("result") is None else status["result"],
            "error": status.get("error") or "",
            "run_dir": run_dir,
        }
        append_row(Path(hydra_cfg.sweep.dir) / SUMMARY_FILE, row)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        path = Path(config.hydra.sweep.dir) / SUMMARY_FILE
        rows = read_summary(path)
        failed = [row for row in rows if row["status"] != "completed"]
        log.info("sweep: %d jobs, %d failed; summary in %s", len(rows), len(failed), path)
        if failed:
            for row in failed:
                print(f"sweep: job {row['job']} ({row['overrides']}) failed: {row['error']}", file=sys.stderr)
            sys.exit(1)


def _safe_result(job_return):
    try:
        return job_return.return_value
    except Exception:  # noqa: BLE001 - a failed job's value is its exception
        return None


def append_row(path: Path, row: dict) -> None:
    """Append ``row`` to the CSV at ``path`` under an exclusive lock (parallel jobs share it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a", newline="") as file:
        fcntl.flock(file, fcntl.LOCK_EX)
        try:
            writer = csv.DictWriter(file, fieldnames=SUMMARY_FIELDS)
            if os.fstat(file.fileno()).st_size == 0:  # under the lock (tell() is the size at open)
                writer.writeheader()
            writer.writerow(row)
            file.flush()
        finally:
            fcntl.flock(file, fcntl.LOCK_UN)


def read_summary(path: str | Path) -> list[dict]:
    """The rows of a ``sweep_summary.csv`` (empty when there is none)."""
    try:
        with open(path, newline="") as file:
            return list(csv.DictReader(file))
    except FileNotFoundError:
        return []


#: longest name of a job's folder in a sweep (a file name may hold 255 bytes)
MAX_JOB_DIRNAME = 160


def job_dirname(num, override_dirname: str) -> str:
    """``<job number>_<overrides>``, the overrides cut to fit a file name (the number keeps it unique;
    ``.hydra/overrides.yaml`` keeps them whole). Registered as the ``job_dirname`` resolver of
    ``hydra.sweep.subdir``.

    Example:
        >>> job_dirname(3, "seed=1")
        '3_seed=1'
        >>> len(job_dirname(12, "optim.lr=0.0012520653814999472," * 20)) == MAX_JOB_DIRNAME
        True
    """
    return f"{num}_{override_dirname}"[:MAX_JOB_DIRNAME]


if not OmegaConf.has_resolver("job_dirname"):
    OmegaConf.register_new_resolver("job_dirname", job_dirname)


# ------------------------------------------------------------------------- core pinning
def core_share(cores: list[int], slots: int, slot: int) -> list[int]:
    """Slot ``slot``'s contiguous share of ``cores`` split into ``slots`` near-equal parts
    (with more slots than cores, slots share cores round-robin)."""
    cores = sorted(cores)
    if slots >= len(cores):
        return [cores[slot % len(cores)]]
    bounds = [round(i * len(cores) / slots) for i in range(slots + 1)]
    return cores[bounds[slot] : bounds[slot + 1]]


_held_slot: tuple[IO[str], int] | None = None  # (file, slot) of the job running in this process
_usable: list[int] | None = None  # the cores this process could use before its first job pinned it


def pin_job_cores(hydra_cfg) -> list[int] | None:
    """Pin this job to its share of the cores when a parallel launcher runs it; the cores, or None.

    The job claims the first free one of ``n_jobs`` slots (an exclusive lock on
    ``<sweep dir>/.cores/slot<i>.lock``, released by :func:`release_job_cores` or at exit), then
    pins every thread of the process to the slot's cores and sets torch's threads to their number.
    """
    import torch

    global _held_slot
    key = PARALLEL_LAUNCHERS.get(hydra_cfg.launcher.get("_target_", ""))
    if key is None:
        return None
    global _usable
    if _usable is None:  # the process's cores before any job of it was pinned
        _usable = sorted(os.sched_getaffinity(0))
    slots = hydra_cfg.launcher.get(key) or 1
    slots = len(_usable) if slots < 0 else slots  # joblib's n_jobs=-1: one job per core
    folder = Path(hydra_cfg.sweep.dir) / ".cores"
    folder.mkdir(parents=True, exist_ok=True)
    release_job_cores()
    for slot in range(slots):
        file = open(folder / f"slot{slot}.lock", "w")
        try:
            fcntl.flock(file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            file.close()
            continue
        _held_slot = (file, slot)
        cores = core_share(_usable, slots, slot)
        _pin(cores)
        torch.set_num_threads(len(cores))
        return cores
    return None  # more running jobs than slots (n_jobs changed mid-sweep): leave the job unpinned


def release_job_cores() -> None:
    """Release the slot this process holds (the next job of a reused worker claims its own)."""
    global _held_slot
    if _held_slot is not None:
        file, _ = _held_slot
        fcntl.flock(file, fcntl.LOCK_UN)
        file.close()
        _held_slot = None
        assert _usable is not None  # set before a slot is held
        _pin(_usable)  # a reused worker's next job starts from all its cores


def _pin(cores: list[int]) -> None:
    """Every thread of this process on ``cores`` (torch's pool may predate the job)."""
    for thread in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(thread), cores)
        except OSError:
            pass

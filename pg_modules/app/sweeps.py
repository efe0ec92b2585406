"""Sweeps: each job's outcome on record and a summary of the sweep (parallel jobs are pinned to
cores by :mod:`pg_modules.app.job_cores`).

* Every run folder gets a ``status.json`` (:func:`write_status`): ``{"status": "completed" |
  "failed" | "interrupted", "result": <final evaluation or null>, "error": <one line or null>,
  "exit_code": ...}``.
* :class:`SweepSummary`, a Hydra callback (``conf/config.yaml`` registers it), appends one row
  per finished job to ``<sweep dir>/sweep_summary.csv`` (:data:`SUMMARY_FIELDS`) as each job
  ends, so the file is whole even if the sweep is killed, and at the end of a sweep logs how
  many jobs failed, prints the command that resumes each one with a checkpoint, and exits 1
  when any failed. A failed job does not stop the others: ``train.py`` returns NaN for it in a
  sweep (the Optuna sweeper records NaN as a failed trial) instead of exiting. A sweep run
  again into its folder appends (``invocation`` 2, 3, ...); a job's outcome is its latest row
  (:func:`latest_rows`), and a job refused because its folder already holds a run gets that
  run's record as its row (a completed job stays completed).

Example:
    >>> import tempfile
    >>> folder = tempfile.mkdtemp()
    >>> write_status(folder, "failed", error="config error: optim.lr = inf: must be ...", exit_code=2)["status"]
    'failed'
    >>> read_status(folder)["exit_code"]
    2
    >>> print(resume_override("multirun/x/0_algo=a2c,seed=0"))
    resume="'multirun/x/0_algo=a2c,seed=0'"
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import logging
import math
import os
import shlex
import sys
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from pg_modules.app.run_folder import CHECKPOINT_NAME, STATUS_FILE, STATUSES, SUMMARY_FILE, hydra_file, resume_override
from pg_modules.utils import atomic_write_text, missing_package

__all__ = [
    "SweepSummary",
    "write_status",
    "read_status",
    "record_job",
    "read_summary",
    "latest_rows",
    "resume_override",
    "resume_command",
    "SUMMARY_FIELDS",
]

log = logging.getLogger("pg_modules")

#: the columns of ``sweep_summary.csv``; ``invocation``: 1 for the sweep's first run into its
#: folder, 2 for the next, ... (a summary written before the column existed reads as 1)
SUMMARY_FIELDS = ("job", "overrides", "status", "result", "error", "run_dir", "invocation")
#: (launcher plugin, the package it runs on, our extra that installs it)
LAUNCHER_PACKAGES = (
    ("hydra_plugins.hydra_joblib_launcher", "joblib", "sweeps"),
    ("hydra_plugins.hydra_submitit_launcher", "submitit", "sweeps"),
    ("hydra_plugins.hydra_ray_launcher", "ray", "ray"),
)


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
    """The ``status.json`` of a run folder, or None when it has none (a run still going, or
    killed) or holds no status record (not JSON, not an object, a status not in :data:`STATUSES`)."""
    path = Path(run_dir) / STATUS_FILE
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):  # UnicodeDecodeError (binary) is a ValueError
        return None
    if not isinstance(record, dict) or record.get("status") not in STATUSES:
        return None
    return record


def _number(value) -> float | None:
    if value is None:
        return None
    value = float(value)
    return None if math.isnan(value) else value


class SweepSummary(Callback):
    """Hydra callback: one ``sweep_summary.csv`` row per finished job, and the sweep's exit code.

    A job's row comes from its folder's ``status.json`` (written by ``train.py``; for a job refused
    because its folder already holds a run, that run's record) or, for a job that raised (Hydra
    marks it failed), from the exception; a job killed before it ended has no row. A single run
    that goes on with a sweep's job in its folder (``resume=<job folder>``) appends that job's new
    outcome too.
    """

    def __init__(self) -> None:
        #: this sweep's invocation in its folder (on_multirun_start); the launchers hand it to
        #: the jobs with the pickled callback
        self.invocation: int | None = None

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        """A launcher whose plugin is installed but whose own package is not: one line, exit 2.
        Else this sweep's invocation number: one more than the summary's last (1 for a new folder)."""
        target = config.hydra.launcher.get("_target_", "")
        for plugin, module, extra in LAUNCHER_PACKAGES:
            if target.startswith(plugin):
                hint = missing_package(
                    f"hydra/launcher={target.rsplit('.', 1)[-1]}", module, install=f'pip install -e ".[{extra}]"'
                )
                if hint is not None:
                    print(f"config error: {hint}", file=sys.stderr)
                    sys.exit(2)
        self.invocation = next_invocation(Path(config.hydra.sweep.dir) / SUMMARY_FILE)

    def on_job_end(self, config: DictConfig, job_return: Any, **kwargs: Any) -> None:
        hydra_cfg = config.hydra
        global _job_outcome
        outcome, _job_outcome = _job_outcome, None
        run_dir = hydra_cfg.runtime.output_dir
        mode = str(hydra_cfg.mode)
        if mode == "RunMode.MULTIRUN":
            summary, job, invocation = Path(hydra_cfg.sweep.dir) / SUMMARY_FILE, hydra_cfg.job.num, self.invocation
        elif mode == "RunMode.RUN":  # a single run: recorded only when it goes on with a sweep's job
            summary = Path(run_dir).parent / SUMMARY_FILE
            earlier = _row_of(summary, run_dir)
            if earlier is None:
                return
            job, run_dir, invocation = earlier.get("job", ""), earlier.get("run_dir") or run_dir, next_invocation(summary)
        else:
            return
        # the folder's record: this job's own, or (a refused job) the run that the folder holds
        status = read_status(run_dir) or outcome
        if status is None:  # the job raised before train.py could record it
            failed = str(getattr(job_return, "status", "")) == "JobStatus.FAILED"
            error = getattr(job_return, "_return_value", None)
            status = {
                "status": "failed" if failed else "completed",
                "result": None if failed else _number(_safe_result(job_return)),
                "error": f"{type(error).__name__}: {error}" if failed else None,
            }
        row = {
            "job": job,
            "overrides": " ".join(hydra_cfg.overrides.task),
            "status": status["status"],
            "result": "" if status.get("result") is None else status["result"],
            "error": status.get("error") or "",
            "run_dir": run_dir,
            "invocation": "" if invocation is None else invocation,
        }
        append_row(summary, row)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        """Log the counts; one line per failed job of this sweep (at its latest outcome), then the
        command that resumes it when its folder holds a checkpoint; exit 1 when any failed."""
        path = Path(config.hydra.sweep.dir) / SUMMARY_FILE
        latest = list(latest_rows(read_summary(path)).values())
        mine = [row for row in latest if self.invocation is None or _invocation(row) == self.invocation]
        failed = [row for row in mine if row.get("status") != "completed"]
        earlier = ""
        if len(latest) > len(mine):
            others = sum(row.get("status") != "completed" for row in latest)
            earlier = f" (with the earlier invocations': {len(latest)} jobs, {others} failed at their latest outcome)"
        log.info("sweep: %d jobs, %d failed%s; summary in %s", len(mine), len(failed), earlier, path)
        if failed:
            for row in failed:
                run_dir = row.get("run_dir") or ""
                error = row.get("error") or ""
                if run_dir:  # a "resume=<folder>" in the job's message, pasteable
                    error = error.replace(f"resume={run_dir}", resume_override(run_dir))
                print(
                    f"sweep: job {row.get('job')} ({row.get('overrides')}) {row.get('status') or 'failed'}: {error}",
                    file=sys.stderr,
                )
                if run_dir and (Path(run_dir) / CHECKPOINT_NAME).is_file():
                    print(f"sweep: resume job {row.get('job')}: {resume_command(run_dir)}", file=sys.stderr)
            sys.exit(1)


def _safe_result(job_return):
    try:
        return job_return.return_value
    except Exception:  # noqa: BLE001 - a failed job's value is its exception
        return None


def append_row(path: Path, row: dict) -> None:
    """Append ``row`` to the CSV at ``path`` under an exclusive lock (parallel jobs share it). A
    file whose header lacks one of the row's columns (a summary from before ``invocation``) is
    first rewritten, atomically, with the column added (its rows' values unchanged, the new one empty)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        file = open(path, "a+", newline="", errors="replace")
        fcntl.flock(file, fcntl.LOCK_EX)
        try:
            same = os.fstat(file.fileno()).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        file.close()  # rewritten while this one waited: lock the new file
    try:
        file.seek(0)
        header = next(csv.reader(file), None)
        if header is None:  # an empty file (under the lock: no other writer has written its header)
            writer = csv.DictWriter(file, fieldnames=[*SUMMARY_FIELDS, *(key for key in row if key not in SUMMARY_FIELDS)])
            writer.writeheader()
            writer.writerow(row)
        elif all(key in header for key in row):
            csv.DictWriter(file, fieldnames=header, restval="").writerow(row)
        else:
            fields = header + [key for key in row if key not in header]
            file.seek(0)
            rows = list(csv.DictReader(file))
            text = io.StringIO()
            writer = csv.DictWriter(text, fieldnames=fields, restval="", extrasaction="ignore")
            writer.writeheader()
            writer.writerows([*rows, row])
            atomic_write_text(path, text.getvalue())
        file.flush()
    finally:
        fcntl.flock(file, fcntl.LOCK_UN)
        file.close()


def read_summary(path: str | Path) -> list[dict]:
    """The rows of a ``sweep_summary.csv``, in the order written (empty when there is none). A
    summary from before the ``invocation`` column reads as invocation 1."""
    try:
        with open(path, newline="", errors="replace") as file:
            rows = list(csv.DictReader(file))
    except FileNotFoundError:
        return []
    for row in rows:
        row.pop(None, None)  # the fields of a row longer than the header
        if not row.get("invocation"):
            row["invocation"] = "1"
    return rows


def _invocation(row: dict) -> int:
    try:
        return int(row.get("invocation") or 1)
    except ValueError:
        return 1


def next_invocation(path: str | Path) -> int:
    """The invocation number of a sweep that starts now into the folder of the summary ``path``."""
    return max((_invocation(row) for row in read_summary(path)), default=0) + 1


def _job_key(row: dict) -> str:
    run_dir = (row.get("run_dir") or "").strip()
    return os.path.normpath(run_dir) if run_dir else f"job {row.get('job', '')}"


def latest_rows(rows: list[dict]) -> dict[str, dict]:
    """Each job's latest row (its outcome), by job folder (``run_dir``; the job number when it has
    none), the jobs in the order they first appear.

    Example:
        >>> rows = [{"job": "0", "status": "failed", "run_dir": "s/0_a"}, {"job": "1", "status": "completed", "run_dir": "s/1_b"},
        ...         {"job": "0", "status": "completed", "run_dir": "s/0_a"}]
        >>> [(row["job"], row["status"]) for row in latest_rows(rows).values()]
        [('0', 'completed'), ('1', 'completed')]
    """
    latest: dict[str, dict] = {}
    for row in rows:
        latest[_job_key(row)] = row
    return latest


def _row_of(summary: Path, run_dir: str) -> dict | None:
    """The latest row of ``summary`` whose job folder is ``run_dir``, if any."""
    if not summary.is_file():
        return None
    real = os.path.realpath(run_dir)
    for row in reversed(read_summary(summary)):
        named = (row.get("run_dir") or "").strip()
        if named and os.path.realpath(named) == real:
            return row
    return None


def _shown(path: str | Path) -> str:
    """``path`` relative to the working folder when it lies under it."""
    relative = os.path.relpath(os.path.abspath(path))
    return str(path) if relative.startswith("..") else relative


def _entry() -> str:
    """How this process was started: ``python -m <module>`` or ``python <script>``."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if spec is not None and spec.name:
        return f"python -m {spec.name.removesuffix('.__main__')}"
    return f"python {shlex.quote(_shown(sys.argv[0]))}" if sys.argv and sys.argv[0] else "python train.py"


def resume_command(run_dir: str | Path, overrides: list[str] | None = None) -> str:
    """The bash command that resumes the run in ``run_dir``: this entry point, the run's last
    overrides (``.hydra/overrides.yaml``, else ``overrides``) but its ``resume=``, then
    :func:`resume_override` of the folder."""
    try:
        saved = OmegaConf.load(hydra_file(run_dir, "overrides"))
        kept = [str(item) for item in saved] if OmegaConf.is_list(saved) else list(overrides or [])
    except Exception:  # noqa: BLE001 - missing or unreadable: the overrides given
        kept = list(overrides or [])
    kept = [item for item in kept if item.lstrip("+~").split("=", 1)[0].strip() != "resume"]
    return " ".join([_entry(), *map(shlex.quote, kept), resume_override(_shown(run_dir))])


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

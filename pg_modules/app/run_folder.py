"""The run folder: its layout (the one place that names its files), its scalar-CSV reader, one
writer per folder (an OS file lock on ``<run folder>/.lock``, held for the life of the process:
the OS releases it on exit, on a crash and on ``kill -9``), and the one-line messages for faults
of the machine while a run writes (disk full, read-only, no permission).

Layout (written by the trainers, Hydra and ``train.py``; read by them and by the report)::

    <run>/.hydra/config.yaml, overrides.yaml, hydra.yaml   Hydra's record of the invocation
    <run>/.hydra/config.<n>.yaml, ...                      an earlier invocation's, kept by a resume
    <run>/logs/scalars/<name>.csv                          "step,value" rows, step = env frames
    <run>/checkpoint.pt, checkpoint-<frames>.pt            the latest checkpoint, older numbered ones
    <run>/status.json                                      how the run ended
    <run>/learning_curve.png, videos/eval_<frames>.mp4     the curve and evaluation videos
    <run>/.lock                                            the writer's lock
    <sweep>/sweep_summary.csv                              one row per finished job

Example:
    >>> import tempfile
    >>> folder = tempfile.mkdtemp()
    >>> lock_run_folder(folder) is None  # this process now holds it
    True
    >>> lock_run_folder(folder) is None  # again: already this process's
    True
    >>> release_run_folder(folder)
    >>> str(scalar_path(folder, "eval/reward_mean").relative_to(folder))
    'logs/scalars/eval/reward_mean.csv'
"""

from __future__ import annotations

import errno
import logging
import os
import re
import shlex
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "LOGS_FOLDER",
    "SCALARS_FOLDER",
    "CHECKPOINT_NAME",
    "STATUS_FILE",
    "STATUSES",
    "SUMMARY_FILE",
    "HYDRA_FOLDER",
    "LOCK_FILE",
    "LEARNING_CURVE",
    "VIDEOS_FOLDER",
    "is_run_folder",
    "hydra_file",
    "scalar_path",
    "UnreadableFile",
    "read_scalar_csv",
    "lock_run_folder",
    "release_run_folder",
    "machine_fault_line",
    "disk_problem",
    "folder_problem",
    "existing_ancestor",
    "quoted_override",
    "resume_override",
    "first_line",
]

#: TorchRL's CSV logger's folder (its ``exp_name``) in a run folder
LOGS_FOLDER = "logs"
#: the scalar CSV files, ``<name>.csv`` (a name may hold ``/``: ``eval/reward_mean``)
SCALARS_FOLDER = Path(LOGS_FOLDER) / "scalars"
#: the latest checkpoint (``checkpoint.keep`` > 1 adds ``checkpoint-<frames>.pt``)
CHECKPOINT_NAME = "checkpoint.pt"
#: how the run ended (:func:`pg_modules.app.sweeps.write_status`)
STATUS_FILE = "status.json"
#: what ``status.json`` may say (``interrupted``: SIGINT/SIGTERM, a checkpoint written)
STATUSES = ("completed", "failed", "interrupted")
#: a sweep's one row per finished job, in the sweep folder (:class:`pg_modules.app.sweeps.SweepSummary`)
SUMMARY_FILE = "sweep_summary.csv"
#: Hydra's record of each invocation (``config.yaml``, ``hydra.yaml``, ``overrides.yaml``)
HYDRA_FOLDER = ".hydra"
#: the learning curve drawn at the end of training
LEARNING_CURVE = "learning_curve.png"
#: evaluation videos, ``eval_<frames>.mp4``
VIDEOS_FOLDER = "videos"
LOCK_FILE = ".lock"
#: run folder (resolved) -> the open lock file this process holds
_HELD: dict[str, int] = {}


def hydra_file(run_dir, name: str) -> Path:
    """Returns the path of Hydra's ``<run_dir>/.hydra/<name>.yaml`` (``name``: ``config``,
    ``overrides``, ``config.1``, ...).

    Example:
        >>> hydra_file("outputs/run", "overrides").as_posix()
        'outputs/run/.hydra/overrides.yaml'
    """
    return Path(run_dir) / HYDRA_FOLDER / f"{name}.yaml"


def is_run_folder(path) -> bool:
    """Returns whether ``path`` is a run folder: one that holds ``.hydra/config.yaml``.

    Example:
        >>> is_run_folder("/tmp")
        False
    """
    return hydra_file(path, "config").is_file()


def scalar_path(run_dir, name: str) -> Path:
    """Returns the CSV file of the logged scalar ``name`` (``train/loss``) in ``run_dir``."""
    return Path(run_dir) / SCALARS_FOLDER / f"{name}.csv"


class UnreadableFile(ValueError):
    """A run's file that cannot be read as what it should be; the message says which and why."""


def read_scalar_csv(path, name: str = "") -> np.ndarray | None:
    """Reads a scalar CSV (``step,value`` rows; a header row or a torn last line skipped).

    Args:
        path: the CSV file.
        name: what the error message calls it (default: ``path``).

    Returns:
        ``[rows, (step, value)]`` as floats, or ``None`` when the file is absent, empty or holds
        no row; :class:`UnreadableFile` (``"<name> unreadable (...)"``) when it is not a text CSV.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "loss.csv"
        >>> _ = path.write_text("10,0.5\\n20,0.25\\n30,")
        >>> read_scalar_csv(path).tolist()
        [[10.0, 0.5], [20.0, 0.25]]
    """
    import csv
    import io

    import numpy as np

    path = Path(path)
    if not path.is_file() or path.stat().st_size == 0:
        return None
    name = name or str(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise UnreadableFile(f"{name} unreadable ({error.strerror or error})") from None
    if b"\0" in data:
        raise UnreadableFile(f"{name} unreadable (NUL bytes: not a text CSV)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise UnreadableFile(f"{name} unreadable (binary: not UTF-8 text)") from None
    rows = []
    try:
        for row in csv.reader(io.StringIO(text, newline="")):
            try:
                rows.append((float(row[0]), float(row[1])))
            except (ValueError, IndexError):
                continue  # a header or a half-written last line
    except csv.Error as error:
        raise UnreadableFile(f"{name} unreadable (not a CSV: {error})") from None
    return np.asarray(rows, dtype=float).reshape(-1, 2) if rows else None


def first_line(error: BaseException) -> str:
    """Returns an exception's first line of text (its type's name when it has none), for
    one-line messages.

    Example:
        >>> first_line(OSError("first\\nsecond")), first_line(MemoryError())
        ('first', 'MemoryError')
    """
    return (str(error).strip().splitlines() or [type(error).__name__])[0]


def lock_run_folder(folder) -> str | None:
    """Take ``folder``'s lock (creating the folder) for this process.

    Args:
        folder: the run folder, as Hydra will use it.

    Returns:
        ``None`` once this process holds it (where the OS has no ``fcntl`` or the file system no
        locks, nothing is locked and a warning says so), else the one line saying that another
        process holds it.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        return None
    path = Path(folder)
    path.mkdir(parents=True, exist_ok=True)
    key = str(path.resolve())
    if key in _HELD:
        return None
    fd = os.open(path / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as error:
        os.close(fd)
        if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return (
                f"run folder {path} is in use by another train.py process: wait for it to end "
                "(or stop it), or choose another hydra.run.dir; nothing here was changed"
            )
        logging.getLogger("pg_modules").warning(
            "run folder %s cannot be locked (%s): going on without a lock", path, error.strerror
        )
        return None
    _HELD[key] = fd
    return None


def release_run_folder(folder) -> None:
    """Give up this process's lock of ``folder`` (a sweep's finished job), if it holds it."""
    fd = _HELD.pop(str(Path(folder).resolve()), None)
    if fd is not None:
        os.close(fd)  # closing the only descriptor releases the flock


def existing_ancestor(path) -> Path:
    """Returns ``path`` itself or its nearest ancestor that exists.

    Example:
        >>> existing_ancestor("/tmp/no/such/folder")
        PosixPath('/tmp')
    """
    path = Path(path)
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def quoted_override(key: str, value) -> str:
    """Returns ``key=value`` quoted for Hydra's override parser (a sweep job's folder name holds
    ``=`` and ``,``) and for bash, where either would read it otherwise, to paste.

    Example:
        >>> print(quoted_override("resume", "outputs/run"))
        resume=outputs/run
        >>> print(quoted_override("resume", "multirun/x/0_algo=a2c,seed=0"))
        resume="'multirun/x/0_algo=a2c,seed=0'"
    """
    from hydra.core.override_parser.types import Quote, QuotedString

    if re.fullmatch(r"[\w./+-]+", str(value)):  # nothing Hydra or bash would read otherwise
        return f"{key}={value}"
    quoted = QuotedString(text=str(value).replace("${", "\\${"), quote=Quote.single).with_quotes()
    if not any(char in quoted for char in '"$`\\!'):
        return f'{key}="{quoted}"'
    return shlex.quote(f"{key}={quoted}")


def resume_override(run_dir) -> str:
    """Returns ``resume=<run_dir>`` ready to paste (:func:`quoted_override`)."""
    return quoted_override("resume", run_dir)


def machine_fault_line(error: OSError, run_dir) -> str:
    """Returns one line for an ``OSError`` of the machine while the run wrote or read its files
    (disk full, read-only file system, no permission, ...), with what stays and what to do.

    Example:
        >>> import errno
        >>> print(machine_fault_line(OSError(errno.ENOSPC, "No space left on device"), "/r"))
        machine error: No space left on device: free space on that disk, then hydra.run.dir=/r (no checkpoint was written yet: this starts it over)
    """
    where = f" ({error.filename})" if error.filename else ""
    reason = error.strerror or str(error) or type(error).__name__
    saved = any(Path(run_dir).glob("checkpoint*.pt"))
    go_on = resume_override(run_dir) if saved else quoted_override("hydra.run.dir", run_dir)
    kept = "the last checkpoint there is intact" if saved else "no checkpoint was written yet: this starts it over"
    if error.errno in (errno.ENOSPC, errno.EDQUOT):
        advice = f"free space on that disk, then {go_on}"
    elif error.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
        advice = f"make it writable, then {go_on}, or choose a writable hydra.run.dir"
    else:
        advice = f"once it is fixed, {go_on}"
    return f"machine error: {reason}{where}: {advice} ({kept})"


def folder_problem(path) -> str | None:
    """Why ``path`` cannot be a folder this run writes to (empty, a file, not writable: a
    read-only file system, no permission), else ``None``; probed by creating and removing a
    temporary folder in its nearest existing ancestor (nothing else is touched).

    Example:
        >>> folder_problem("")
        'is empty: give a folder path'
        >>> folder_problem("/proc/new_run")
        'cannot be created: /proc is not writable (No such file or directory)'
    """
    text = "" if path is None else str(path)
    if not text.strip():
        return "is empty: give a folder path"
    folder = Path(text)
    if folder.exists() and not folder.is_dir():
        return "is a file, not a folder"
    ancestor = existing_ancestor(folder)
    if not ancestor.is_dir():
        return f"cannot be created: {ancestor} is a file"
    try:
        os.rmdir(tempfile.mkdtemp(dir=ancestor, prefix=".pg-write-check-"))
    except OSError as error:
        where = "is on a read-only file system" if error.errno == errno.EROFS else "is not writable"
        return f"cannot be {'written' if ancestor == folder else 'created'}: {ancestor} {where} ({error.strerror})"
    return None


def disk_problem(folder) -> str | None:
    """Returns one line when ``folder``'s disk cannot take the run's next checkpoint (less free
    space than twice the folder's newest ``checkpoint.pt``, and 1 MB), else ``None``.

    Example:
        >>> disk_problem("/tmp") is None
        True
    """
    path = existing_ancestor(folder)
    checkpoint = Path(folder, CHECKPOINT_NAME)
    need = max(2 * (checkpoint.stat().st_size if checkpoint.is_file() else 0), 2**20)
    free = shutil.disk_usage(path).free
    if free >= need:
        return None
    return (
        f"machine error: the disk of {folder} has {free} bytes free, too little for the next checkpoint "
        f"(about {need} bytes): free space on it and run again; nothing was changed"
    )

"""One writer per run folder: an OS file lock on ``<run folder>/.lock``, held for the life of
the process (the OS releases it on exit, on a crash and on ``kill -9``), and the one-line
messages for faults of the machine while a run writes (disk full, read-only, no permission).

Example:
    >>> import tempfile
    >>> folder = tempfile.mkdtemp()
    >>> lock_run_folder(folder) is None  # this process now holds it
    True
    >>> lock_run_folder(folder) is None  # again: already this process's
    True
    >>> release_run_folder(folder)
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

__all__ = [
    "LOCK_FILE",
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

LOCK_FILE = ".lock"
#: run folder (resolved) -> the open lock file this process holds
_HELD: dict[str, int] = {}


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
    checkpoint = Path(folder, "checkpoint.pt")
    need = max(2 * (checkpoint.stat().st_size if checkpoint.is_file() else 0), 2**20)
    free = shutil.disk_usage(path).free
    if free >= need:
        return None
    return (
        f"machine error: the disk of {folder} has {free} bytes free, too little for the next checkpoint "
        f"(about {need} bytes): free space on it and run again; nothing was changed"
    )

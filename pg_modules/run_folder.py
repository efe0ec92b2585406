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
"""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

__all__ = ["LOCK_FILE", "lock_run_folder", "machine_fault_line", "disk_problem"]

LOCK_FILE = ".lock"
#: run folder (resolved) -> the open lock file this process holds
_HELD: dict[str, int] = {}


def lock_run_folder(folder) -> str | None:
    """Take ``folder``'s lock (creating the folder) for this process, or, when another process
    holds it, the one line saying so (``None`` once taken). Where the OS has no ``fcntl``
    (Windows), nothing is locked."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        return None
    path = Path(folder).expanduser()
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
        raise
    _HELD[key] = fd
    return None


def machine_fault_line(error: OSError, run_dir) -> str:
    """One line for an ``OSError`` of the machine while the run wrote (disk full, read-only
    file system, no permission, out of file handles), with what stays and what to do.

    Example:
        >>> import errno
        >>> print(machine_fault_line(OSError(errno.ENOSPC, "No space left on device", "/r/checkpoint.pt"), "/r"))
        machine error: No space left on device writing /r/checkpoint.pt: free space on that disk and resume=/r (the last checkpoint there is intact)
    """
    from pg_modules.sweeps import resume_override

    where = f" writing {error.filename}" if error.filename else ""
    reason = error.strerror or str(error)
    if error.errno in (errno.ENOSPC, errno.EDQUOT):
        advice = f"free space on that disk and {resume_override(run_dir)}"
    elif error.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
        advice = f"make it writable and {resume_override(run_dir)}, or choose a writable hydra.run.dir"
    else:
        advice = f"{resume_override(run_dir)} once it is fixed"
    return f"machine error: {reason}{where}: {advice} (the last checkpoint there is intact)"


def disk_problem(folder) -> str | None:
    """One line when ``folder``'s disk cannot take the run's next checkpoint (less free space
    than twice the folder's newest ``checkpoint.pt``, and 1 MB), else ``None``."""
    path = Path(folder).expanduser()
    while not path.exists():
        path = path.parent
    checkpoint = Path(folder, "checkpoint.pt")
    need = max(2 * (checkpoint.stat().st_size if checkpoint.is_file() else 0), 2**20)
    free = shutil.disk_usage(path).free
    if free >= need:
        return None
    return (
        f"machine error: the disk of {folder} has {free} bytes free, too little for the next checkpoint "
        f"(about {need} bytes): free space on it and run again; nothing was changed"
    )

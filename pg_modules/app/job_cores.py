"""Parallel sweep jobs pinned to cores: under a parallel launcher (``hydra/launcher=joblib``), each
running job claims one of ``n_jobs`` slots (a lock file held for the job's life) and is pinned to
that slot's share of the usable cores, torch threads included; the ALE's native threads follow the
pinning (``env.num_threads=0``: one per usable core).

Example:
    >>> core_share([0, 1, 2, 3], slots=2, slot=1)
    [2, 3]
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
from typing import IO

__all__ = ["PARALLEL_LAUNCHERS", "core_share", "pin_job_cores", "release_job_cores"]

#: launchers whose jobs run side by side on this machine, and the config key of their parallelism
PARALLEL_LAUNCHERS = {"hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher": "n_jobs"}


def core_share(cores: list[int], slots: int, slot: int) -> list[int]:
    """Returns slot ``slot``'s contiguous share of ``cores`` split into ``slots`` near-equal parts.

    Args:
        cores: the usable cores.
        slots: the number of slots (parallel jobs); with more slots than cores, slots share cores
            round-robin.
        slot: this job's slot, ``0 <= slot < slots``.

    Example:
        >>> core_share([0, 1], slots=4, slot=3)
        [1]
    """
    cores = sorted(cores)
    if slots >= len(cores):
        return [cores[slot % len(cores)]]
    bounds = [round(i * len(cores) / slots) for i in range(slots + 1)]
    return cores[bounds[slot] : bounds[slot + 1]]


_held_slot: tuple[IO[str], int] | None = None  # (file, slot) of the job running in this process
_usable: list[int] | None = None  # the cores this process could use before its first job pinned it


def pin_job_cores(hydra_cfg) -> list[int] | None:
    """Pins this job to its share of the cores when a parallel launcher runs it.

    The job claims the first free one of ``n_jobs`` slots (an exclusive lock on
    ``<sweep dir>/.cores/slot<i>.lock``, released by :func:`release_job_cores` or at exit), then
    pins every thread of the process to the slot's cores and sets torch's threads to their number.

    Args:
        hydra_cfg: the job's Hydra config (``hydra.launcher``, ``hydra.sweep.dir``).

    Returns:
        The cores, or ``None`` when the launcher is not parallel or no slot is free.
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
    """Releases the slot this process holds (the next job of a reused worker claims its own)."""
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

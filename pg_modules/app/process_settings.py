"""Process settings ``train.py`` makes before torch loads: OpenMP's spin-wait and malloc's trimming.

* **OpenMP's spin-wait.** torch's CPU threads are an OpenMP team (GNU libgomp in the PyPI
  wheels). After each parallel region its idle threads busy-wait for the next one, for 300,000
  spins by default, before they sleep: milliseconds, each on a core of its own. The ALE's native
  vector env steps its games on threads of its own right after the policy's forward pass, and a
  spinning thread there takes one of the cores they need. :func:`limit_openmp_spin` sets
  ``GOMP_SPINCOUNT`` to :data:`SPIN_COUNT` (about 75 us at the 25 ns a spin measured here): long
  enough to bridge the gaps between the operations of one forward or backward pass. libgomp
  reads its environment once, when torch loads it, so this is set before torch is imported or
  not at all; a ``GOMP_SPINCOUNT`` or ``OMP_WAIT_POLICY`` of the user's is left as it is.
* **Freed memory kept.** glibc's malloc serves large blocks (the temporaries of the Nature CNN's
  update, 1-7 MB each) with fresh ``mmap`` pages, or trims its heap when they are freed, so the
  next update faults its pages in again. :func:`keep_freed_memory` raises malloc's mmap and trim
  thresholds (``mallopt``) to :data:`MALLOC_THRESHOLDS`, so that freed blocks stay in the heap
  for the next update (the resident memory stays at its peak instead of falling between
  updates). Where ``MALLOC_MMAP_THRESHOLD_`` or ``MALLOC_TRIM_THRESHOLD_`` is set, or the C
  library is not glibc, nothing is changed.

Measurements: ``docs/design.md``, "OpenMP's spin-wait beside the ALE's threads" and "malloc's
thresholds". :func:`process_note` is the run log's line of them.

Example:
    >>> process_note().startswith("OpenMP wait: ")
    True
"""

from __future__ import annotations

import ctypes
import os
import sys

__all__ = [
    "SPIN_COUNT",
    "WAIT_VARIABLES",
    "MALLOC_THRESHOLDS",
    "SETTING_VARIABLES",
    "limit_openmp_spin",
    "keep_freed_memory",
    "process_note",
]

#: ``GOMP_SPINCOUNT`` of ``train.py``'s runs: spins of an idle OpenMP thread before it sleeps
SPIN_COUNT = 3000

#: the environment variables that set how libgomp's idle threads wait
WAIT_VARIABLES = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")

#: ``mallopt`` parameter -> (its number in glibc's ``malloc.h``, the value set, its environment variable)
MALLOC_THRESHOLDS = {
    "M_MMAP_THRESHOLD": (-3, 32 * 2**20, "MALLOC_MMAP_THRESHOLD_"),  # glibc's largest: blocks below it come from the heap
    "M_TRIM_THRESHOLD": (-1, 2**30, "MALLOC_TRIM_THRESHOLD_"),  # free memory kept at the heap's top before trimming
}

#: :func:`process_note`'s words where neither of :data:`WAIT_VARIABLES` is set
DEFAULT_WAIT = "libgomp's default"

#: every environment variable of a setting the user may have made already (kept as they are)
SETTING_VARIABLES = (*WAIT_VARIABLES, *(variable for _, _, variable in MALLOC_THRESHOLDS.values()))

#: what :func:`keep_freed_memory` did in this process (for :func:`process_note`)
_malloc_state = {"note": "malloc: glibc's thresholds"}


def limit_openmp_spin() -> bool:
    """Sets ``GOMP_SPINCOUNT`` to :data:`SPIN_COUNT` where it can still take effect: torch not
    imported yet, and neither of :data:`WAIT_VARIABLES` set already.

    Returns:
        Whether it was set.

    Example:
        >>> import torch
        >>> limit_openmp_spin()  # torch is loaded: too late, nothing set
        False
    """
    if "torch" in sys.modules or any(name in os.environ for name in WAIT_VARIABLES):
        return False
    os.environ["GOMP_SPINCOUNT"] = str(SPIN_COUNT)
    return True


def keep_freed_memory() -> bool:
    """Sets glibc malloc's mmap and trim thresholds to :data:`MALLOC_THRESHOLDS` (``mallopt``),
    unless their environment variables are set or the C library is not glibc.

    Returns:
        Whether they were set.

    Example:
        >>> keep_freed_memory() == process_note().endswith("trim threshold 1024 MiB)")
        True
    """
    if any(variable in os.environ for _, _, variable in MALLOC_THRESHOLDS.values()):
        _malloc_state["note"] = "malloc: the environment's thresholds"
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):  # not glibc (macOS, musl, Windows)
        return False
    if not all(mallopt(number, value) == 1 for number, value, _ in MALLOC_THRESHOLDS.values()):
        return False
    mmap_mb = MALLOC_THRESHOLDS["M_MMAP_THRESHOLD"][1] // 2**20
    trim_mb = MALLOC_THRESHOLDS["M_TRIM_THRESHOLD"][1] // 2**20
    _malloc_state["note"] = f"malloc: freed memory kept (mmap threshold {mmap_mb} MiB, trim threshold {trim_mb} MiB)"
    return True


def process_note() -> str:
    """How torch's idle OpenMP threads wait (as the environment says) and malloc's thresholds, for a run's log.

    Returns:
        ``"OpenMP wait: GOMP_SPINCOUNT=3000; malloc: freed memory kept (...)"``, or ``"OpenMP wait:
        libgomp's default; malloc: glibc's thresholds"`` where nothing was set.

    Example:
        >>> process_note().split("; ")[1].startswith("malloc: ")
        True
    """
    settings = [f"{name}={os.environ[name]}" for name in WAIT_VARIABLES if name in os.environ]
    return f"OpenMP wait: {', '.join(settings) or DEFAULT_WAIT}; {_malloc_state['note']}"

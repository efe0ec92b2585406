"""How long torch's idle OpenMP threads spin: ``train.py`` caps it before torch loads.

torch's CPU threads are an OpenMP team (GNU libgomp in the PyPI wheels). After each parallel
region its idle threads busy-wait for the next one, for 300,000 spins by default, before they
sleep: milliseconds, each on a core of its own. The ALE's native vector env steps its games on
threads of its own right after the policy's forward pass, and there a spinning thread takes one
of the cores those threads need (on 2 cores, a 16-env Pong step took ~4.5 ms after a forward
pass against ~2.5 ms back to back). :func:`limit_openmp_spin` sets ``GOMP_SPINCOUNT`` to
:data:`SPIN_COUNT` (about 75 us at the 25 ns a spin measured here): long enough to bridge the
gaps between the parallel regions of one forward or backward pass, short enough that the
threads sleep before the env steps. Measurements: ``docs/design.md``, "OpenMP's spin-wait
beside the ALE's threads".

libgomp reads its environment once, when torch loads it, so the cap is set before torch is
imported or not at all; a ``GOMP_SPINCOUNT`` or ``OMP_WAIT_POLICY`` of the user's is left as it is.

Example:
    >>> openmp_note().startswith("OpenMP wait: ")
    True
"""

from __future__ import annotations

import os
import sys

__all__ = ["SPIN_COUNT", "WAIT_VARIABLES", "limit_openmp_spin", "openmp_note"]

#: ``GOMP_SPINCOUNT`` of ``train.py``'s runs: spins of an idle OpenMP thread before it sleeps
SPIN_COUNT = 3000

#: the environment variables that set how libgomp's idle threads wait
WAIT_VARIABLES = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")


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


def openmp_note() -> str:
    """How torch's idle OpenMP threads wait, as the environment says (for a run's log).

    Returns:
        ``"OpenMP wait: GOMP_SPINCOUNT=3000"``, or ``"OpenMP wait: libgomp's default"`` where
        neither of :data:`WAIT_VARIABLES` is set.
    """
    settings = [f"{name}={os.environ[name]}" for name in WAIT_VARIABLES if name in os.environ]
    return "OpenMP wait: " + (", ".join(settings) or "libgomp's default")

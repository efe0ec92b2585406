"""A run's ``threads``: torch's CPU threads, ``auto`` measured once per machine and network.

``threads=N`` (N >= 1) sets N threads, ``threads=0`` leaves torch's default. ``threads=auto`` on
the CPU with more than one usable core (``os.sched_getaffinity``: a ``taskset`` or a sweep job's
share of the cores counts) times a float32 forward and backward of the run's network on a batch
of the run's update size (:func:`~pg_modules.app.builders.precision.timing_batch`) with one
thread and with one per usable core (the mean call: a core that another process takes now
and then makes the calls that use it wait), and takes the fewest threads unless more are
:data:`~pg_modules.modules.precision.THREADS_MARGIN` times faster
(:func:`~pg_modules.modules.precision.fastest_threads`). One usable core is one thread; on a GPU
torch's default is left. The timings share ``precision=auto``'s cache
(:func:`~pg_modules.app.builders.precision.cache_file`) for :data:`THREADS_CACHE_SECONDS`: what
a second core gives depends on the rest of the machine's load (a virtual machine's neighbours),
which changes from hour to hour where the instruction set does not.

Example:
    >>> from hydra import compose, initialize_config_dir
    >>> from pg_modules.app.builders.envs import make_env
    >>> from pg_modules.app.config import CONF_DIR
    >>> with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
    ...     cfg = compose("config", overrides=["env=cartpole", "threads=1"])
    >>> choice = threads_choice(cfg, make_env(cfg.env, seed=0), torch.device("cpu"))
    >>> choice.count, choice.note
    (1, 'threads=1')
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import torch

from pg_modules.app.builders.precision import (
    cache_file,
    network_key,
    read_cache,
    timing_batch,
    timing_example,
    valid_timings,
    write_cache,
)
from pg_modules.modules.precision import THREADS_MARGIN, fastest_threads, time_threads

__all__ = [
    "ThreadsChoice",
    "threads_choice",
    "collection_threads",
    "usable_cores",
    "set_threads",
    "THREADS_CACHE_SECONDS",
    "ONE_THREAD_BACKENDS",
]

#: env backends whose collection ``collector.threads=auto`` runs on one torch thread (see
#: :func:`collection_threads`)
ONE_THREAD_BACKENDS = ("pong",)

#: how long ``threads=auto`` keeps a measurement (seconds since ``measured_at`` in its cache entry)
THREADS_CACHE_SECONDS = 3600.0


@dataclass(frozen=True)
class ThreadsChoice:
    """Torch's CPU thread count (``None``: torch's default) and the log line that says how it was chosen."""

    count: int | None
    note: str


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity, else the machine's count)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def set_threads(threads) -> None:
    """Sets torch's CPU threads for an explicit ``threads`` (N >= 1); ``0`` and ``"auto"`` leave them as they are."""
    if threads != "auto" and threads:
        torch.set_num_threads(int(threads))


def threads_choice(cfg, env, device: torch.device) -> ThreadsChoice:
    """``cfg.threads`` resolved for the run's network on ``env``'s observations (module docstring),
    torch's thread count set to it.

    Args:
        cfg: the run config (``threads``, ``network``, ``algo``, ``collector``).
        env: the training env (its observation spec and batch size).
        device: the device the networks train on.

    Returns:
        the :class:`ThreadsChoice`; under ``auto`` with a measurement its note gives the timings.
    """
    if cfg.threads != "auto":
        set_threads(cfg.threads)
        return ThreadsChoice(int(cfg.threads) or None, f"threads={cfg.threads}")
    if device.type != "cpu":
        return ThreadsChoice(
            None, f"threads=auto: torch's default ({torch.get_num_threads()}; the networks train on {device.type})"
        )
    cores = usable_cores()
    if cores == 1:
        torch.set_num_threads(1)
        return ThreadsChoice(1, "threads=auto: 1 (1 usable core)")
    spec = env.observation_spec["observation"]
    shape = tuple(spec.shape[len(env.batch_size) :])
    batch = timing_batch(cfg, env)
    counts = (1, cores)
    key = f"threads {list(counts)}; {network_key(cfg, device, shape, spec.dtype, batch)}"
    names = [str(count) for count in counts]
    cached = read_cache().get(key)
    if valid_timings(cached, [*names, "measured_at"]) and 0 <= time.time() - cached["measured_at"] < THREADS_CACHE_SECONDS:
        timings, source = {count: cached[str(count)] for count in counts}, f"cached in {cache_file()}"
    else:
        timings, source = time_threads(*timing_example(cfg.network, spec, shape, batch, device), counts), "measured"
        write_cache(key, {**{str(count): seconds for count, seconds in timings.items()}, "measured_at": time.time()})
    count = fastest_threads(timings)
    torch.set_num_threads(count)
    figures = ", ".join(f"{n} thread{'s' if n > 1 else ''} {seconds * 1e3:.2f} ms" for n, seconds in timings.items())
    note = (
        f"threads=auto: {count} (float32 forward+backward of network={cfg.network.name} on {batch} observations: "
        f"{figures}, mean calls, more threads taken from {THREADS_MARGIN}x faster; {source})"
    )
    return ThreadsChoice(count, note)


def collection_threads(cfg, device: torch.device, threads: int) -> int:
    """Torch's CPU threads while the collector runs (``collector.threads``); the update keeps ``threads``.

    ``collector.threads=N`` sets N. ``auto``: 1 for the backends of :data:`ONE_THREAD_BACKENDS`
    (``env=pong``) with the policy in this process on the CPU (``collector.kind=single``), else
    ``threads`` (why and the measurements: ``docs/design.md``, ``benchmarks/collection_threads.py``).

    Args:
        cfg: the run config (``collector``, ``env.backend``).
        device: the device the networks run on.
        threads: the run's torch threads (``threads`` resolved).

    Returns:
        The thread count for collection.

    Example:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"collector": {"kind": "single", "threads": "auto"}, "env": {"backend": "pong"}})
        >>> collection_threads(cfg, torch.device("cpu"), 2)
        1
        >>> cfg.env.backend = "atari"
        >>> collection_threads(cfg, torch.device("cpu"), 2)
        2
    """
    chosen = cfg.collector.get("threads", "auto")
    if chosen != "auto":
        return int(chosen)
    one = cfg.env.backend in ONE_THREAD_BACKENDS and cfg.collector.get("kind", "single") == "single"
    return 1 if one and device.type == "cpu" else threads

"""A run's ``precision``: the dtype its networks compute in, ``auto`` measured once per machine and network.

``precision=float32`` and ``precision=bfloat16`` are taken as they are. ``precision=auto`` on a
device with bfloat16 instructions (:func:`~pg_modules.modules.precision.bf16_capable`) times a
forward and backward of the run's network, float32 against bfloat16 autocast, on a batch of
the run's update size (:func:`timing_batch`), and takes the faster
(:func:`~pg_modules.modules.precision.fastest_precision`). The timings are cached in
``precision.json`` under ``$PG_MODULES_CACHE`` (default ``~/.cache/pg_modules``), keyed by the
machine, torch, the threads, the device, the network config, the observations and the batch,
so that every run of a sweep on one machine takes the same choice; a cache that cannot be read
or written is measured anew, and the run goes on.

Example:
    >>> from hydra import compose, initialize_config_dir
    >>> from pg_modules.app.builders.envs import make_env
    >>> from pg_modules.app.config import CONF_DIR
    >>> with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
    ...     cfg = compose("config", overrides=["env=cartpole", "precision=float32"])
    >>> choice = precision_choice(cfg, make_env(cfg.env, seed=0), torch.device("cpu"))
    >>> choice.dtype, choice.note
    (torch.float32, 'precision=float32')
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TypeGuard

import torch
from omegaconf import OmegaConf

from pg_modules.app.builders.modules import build_network
from pg_modules.modules.precision import (
    AUTO_MARGIN,
    bf16_capable,
    cpu_bf16_support,
    cpu_model,
    fastest_precision,
    resolve_precision,
    time_precisions,
)

__all__ = [
    "CACHE_VARIABLE",
    "MAX_TIMING_BATCH",
    "PrecisionChoice",
    "cache_file",
    "precision_choice",
    "timing_batch",
    "timing_example",
    "network_key",
    "read_cache",
    "write_cache",
    "valid_timings",
]

#: the environment variable naming the cache folder
CACHE_VARIABLE = "PG_MODULES_CACHE"
#: the largest batch ``precision=auto`` times (a larger update batch scales both precisions alike)
MAX_TIMING_BATCH = 256


@dataclass(frozen=True)
class PrecisionChoice:
    """The networks' dtype and the log line that says how it was chosen."""

    dtype: torch.dtype
    note: str


def cache_file() -> Path:
    """``precision.json`` in ``$PG_MODULES_CACHE``, else in ``$XDG_CACHE_HOME/pg_modules``, else ``~/.cache/pg_modules``."""
    folder = os.environ.get(CACHE_VARIABLE)
    if folder:
        return Path(folder) / "precision.json"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "pg_modules" / "precision.json"


def timing_batch(cfg, env) -> int:
    """The batch a gradient step of ``cfg`` sees (``algo.batch_size``, ``algo.minibatch_size``,
    else one collected batch), at most :data:`MAX_TIMING_BATCH`."""
    algo, collector = cfg.algo, cfg.collector
    batch = algo.get("batch_size") or algo.get("minibatch_size")
    if not batch:
        steps = collector.mode == "steps"
        batch = env.batch_size.numel() * collector.steps_per_env if steps else collector.frames_per_batch
    return max(1, min(int(batch), MAX_TIMING_BATCH))


def precision_choice(cfg, env, device: torch.device) -> PrecisionChoice:
    """``cfg.precision`` resolved for the run's network on ``env``'s observations (module docstring).

    Args:
        cfg: the run config (``precision``, ``network``, ``algo``, ``collector``, ``threads``).
        env: the training env (its observation spec and batch size).
        device: the device the networks train on.

    Returns:
        the :class:`PrecisionChoice`; under ``auto`` its note gives both timings.
    """
    name = cfg.precision
    if name != "auto":
        return PrecisionChoice(resolve_precision(name, device), f"precision={name}")
    if not bf16_capable(device):
        return PrecisionChoice(torch.float32, f"precision=auto: float32 ({device.type} has no bfloat16 instructions)")
    spec = env.observation_spec["observation"]
    shape = tuple(spec.shape[len(env.batch_size) :])
    batch = timing_batch(cfg, env)
    key = _cache_key(cfg, device, shape, spec.dtype, batch)
    cached = read_cache().get(key)
    if valid_timings(cached, ("float32", "bfloat16")):
        timings, source = cached, f"cached in {cache_file()}"
    else:
        timings, source = time_precisions(*timing_example(cfg.network, spec, shape, batch, device)), "measured"
        write_cache(key, timings)
    dtype = fastest_precision(timings)
    ratio = timings["float32"] / timings["bfloat16"]
    note = (
        f"precision=auto: {str(dtype).removeprefix('torch.')} (forward+backward of network={cfg.network.name} on "
        f"{batch} observations: float32 {timings['float32'] * 1e3:.2f} ms, bfloat16 {timings['bfloat16'] * 1e3:.2f} ms, "
        f"bfloat16 {ratio:.2f}x as fast, taken from {AUTO_MARGIN}x; {source})"
    )
    return PrecisionChoice(dtype, note)


def _cache_key(cfg, device: torch.device, shape, dtype: torch.dtype, batch: int) -> str:
    return f"{network_key(cfg, device, shape, dtype, batch)}; {torch.get_num_threads()} threads"


def network_key(cfg, device: torch.device, shape, dtype: torch.dtype, batch: int) -> str:
    """What a timing of the run's network depends on: the hardware, torch, the device, the network
    config, the observations and the batch (a cache key, with what else was timed)."""
    hardware = torch.cuda.get_device_name(device) if device.type == "cuda" else f"{cpu_model()} ({cpu_bf16_support()})"
    network = json.dumps(OmegaConf.to_container(cfg.network, resolve=True), sort_keys=True)
    return (
        f"{hardware}; torch {torch.__version__}; {device.type}; "
        f"{network}; observations {list(shape)} {str(dtype).removeprefix('torch.')}; batch {batch}"
    )


def timing_example(network_cfg, spec, shape, batch: int, device: torch.device) -> tuple[torch.nn.Module, torch.Tensor]:
    """A throwaway network of ``network_cfg`` and a random batch of ``batch`` observations of ``spec``
    to time it on; the RNG streams are left as they were."""
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        network = build_network(network_cfg, shape, 1).to(device)
        envs = math.prod(spec.shape[: len(spec.shape) - len(shape)])
        example = spec.rand((math.ceil(batch / envs),)).reshape(-1, *shape)[:batch].to(device)
    return network, example


def valid_timings(timings, names) -> TypeGuard[dict[str, float]]:
    """Whether a cache entry holds a positive number of seconds for each of ``names``."""
    return isinstance(timings, dict) and all(isinstance(timings.get(name), (int, float)) and timings[name] > 0 for name in names)


def read_cache() -> dict:
    """The timings cache (:func:`cache_file`): ``{key: {name: seconds}}``, empty when missing or unreadable."""
    try:
        cache = json.loads(cache_file().read_text())
    except (OSError, ValueError):  # none yet, unreadable, or not JSON: measure anew
        return {}
    return cache if isinstance(cache, dict) else {}


def write_cache(key: str, timings: dict) -> None:
    """Adds ``key`` to the cache file, written whole to a temporary file and renamed over it (two
    runs writing at once leave one of their files, never a torn one); a failure is ignored."""
    path, temporary = cache_file(), None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        cache = read_cache()
        cache[key] = timings
        handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=".precision-", suffix=".json")
        with os.fdopen(handle, "w") as out:
            json.dump(cache, out, indent=1, sort_keys=True)
        os.replace(temporary, path)
    except OSError:  # a read-only or full disk: the next run measures again
        if temporary is not None:
            with contextlib.suppress(OSError):
                os.unlink(temporary)

"""Pong throughput: raw native ALE vector env vs. ``make_pong_env`` + TorchRL ``Collector``.

Measures, in one run and with the same env count and frame settings:

(a) the raw :class:`ale_py.vector_env.AtariVectorEnv` (built by
    :func:`benchmarks.ale_reference.make_ale_vector_env`, raw RGB frames) stepping
    random actions from the agent's action subset, no TorchRL;
(b) :func:`pg_modules.envs.pong.make_pong_env` rolled out by a
    :class:`torchrl.collectors.Collector` with a random policy;

and prints both rates (agent steps per second, one agent step = one sub-env
step = ``frameskip`` emulator frames) and the ratio b/a.

Usage::

    python benchmarks/pong_raw_rate.py --num-envs 16 --steps 16384 --repeats 3

:func:`raw_ale_rate` can be imported by other benchmarks to measure the raw
baseline in the same run (the rates of this machine vary from run to run)::

    >>> from benchmarks.pong_raw_rate import raw_ale_rate
    >>> rate = raw_ale_rate(2, 4, 0.25, 20)  # 20 vector steps of 2 envs
    >>> rate > 0
    True
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

# run from a checkout: python benchmarks/pong_raw_rate.py (first on the path: TorchRL's wheel installs a
# top-level ``benchmarks`` namespace package of its own)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.ale_reference import make_ale_vector_env, make_pong_env  # noqa: E402
from pg_modules.modules.precision import machine_line  # noqa: E402


def raw_ale_rate(
    num_envs: int,
    frameskip: int,
    repeat_action_probability: float,
    seconds_or_steps: float | int,
    *,
    num_threads: int = 0,
    actions=(3, 2),
    env_id: str = "ALE/Pong-v5",
    warmup_steps: int = 10,
    seed: int = 0,
) -> float:
    """Agent steps/s of the raw native ALE vector env stepping random actions.

    Same settings as :func:`~pg_modules.envs.pong.make_pong_env` (raw RGB
    frames, no preprocessing on the ALE side, same-step auto-reset).

    Args:
        num_envs (int): number of sub-environments.
        frameskip (int): emulator frames per agent step.
        repeat_action_probability (float): sticky-action probability.
        seconds_or_steps (float or int): a ``float`` is a duration in seconds to
            step for; an ``int`` is a number of vector steps (each is
            ``num_envs`` agent steps).
        num_threads (int, optional): ALE worker threads, 0 = auto (as in
            ``make_pong_env``). Defaults to 0.
        actions (sequence of int, optional): ALE action ids drawn uniformly.
            Defaults to ``(3, 2)``, the action subset of ``make_pong_env``.
        env_id (str, optional): ALE env id. Defaults to ``"ALE/Pong-v5"``.
        warmup_steps (int, optional): untimed vector steps after the reset.
            Defaults to 10.
        seed (int, optional): reset seed and action RNG seed. Defaults to 0.

    Returns:
        Agent steps per second (float).

    Example:
        >>> raw_ale_rate(2, 4, 0.25, 0.2) > 0  # step for 0.2 s
        True
    """
    venv = make_ale_vector_env(
        env_id=env_id,
        num_envs=num_envs,
        frameskip=frameskip,
        repeat_action_probability=repeat_action_probability,
        num_threads=num_threads,
    )
    try:
        venv.reset(seed=seed)
        rng = np.random.default_rng(seed)
        action_ids = np.asarray(actions, dtype=np.int64)
        pool = action_ids[rng.integers(0, len(action_ids), size=(4096, num_envs))]
        for t in range(warmup_steps):
            venv.step(pool[t % len(pool)])
        steps = 0
        if isinstance(seconds_or_steps, int):
            t0 = time.perf_counter()
            for steps in range(1, seconds_or_steps + 1):
                venv.step(pool[steps % len(pool)])
            elapsed = time.perf_counter() - t0
        else:
            t0 = time.perf_counter()
            deadline = t0 + float(seconds_or_steps)
            while True:
                venv.step(pool[steps % len(pool)])
                steps += 1
                now = time.perf_counter()
                if now >= deadline:
                    break
            elapsed = now - t0
    finally:
        venv.close()
    return steps * num_envs / elapsed


def collector_rate(
    num_envs: int,
    steps: int,
    *,
    frameskip: int = 4,
    repeat_action_probability: float = 0.25,
    num_threads: int = 0,
    frames_per_batch: int | None = None,
    backend: str = "ale_vector",
    seed: int = 0,
) -> float:
    """Agent steps/s of ``make_pong_env`` rolled out by a ``Collector`` with a random policy.

    The first batch is a warm-up and is not timed; then at least ``steps``
    agent steps are collected and timed (whole batches).

    Args:
        num_envs (int): number of sub-environments.
        steps (int): agent steps to time (rounded up to whole batches).
        frameskip (int, optional): emulator frames per agent step. Defaults to 4.
        repeat_action_probability (float, optional): sticky actions. Defaults to 0.25.
        num_threads (int, optional): ALE threads, 0 = auto. Defaults to 0.
        frames_per_batch (int, optional): collector batch size in agent steps.
            Defaults to ``128 * num_envs``.
        backend (str, optional): ``make_pong_env`` backend. Defaults to ``"ale_vector"``.
        seed (int, optional): env seed. Defaults to 0.

    Returns:
        Agent steps per second (float).

    Example:
        >>> collector_rate(2, 64, frames_per_batch=32) > 0
        True
    """
    from torchrl.collectors import Collector

    frames_per_batch = frames_per_batch or 128 * num_envs
    n_batches = max(1, -(-steps // frames_per_batch))
    env = make_pong_env(
        num_envs=num_envs,
        seed=seed,
        frameskip=frameskip,
        repeat_action_probability=repeat_action_probability,
        num_threads=num_threads,
        backend=backend,
    )
    collector = Collector(
        env,
        policy=None,  # random policy from the env's action spec
        frames_per_batch=frames_per_batch,
        total_frames=frames_per_batch * (n_batches + 1),
    )
    try:
        it = iter(collector)
        next(it)  # warm-up batch
        n = 0
        t0 = time.perf_counter()
        for batch in it:
            n += batch.numel()
        elapsed = time.perf_counter() - t0
    finally:
        collector.shutdown()
    return n / elapsed


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=16384, help="agent steps timed per measurement")
    parser.add_argument("--frameskip", type=int, default=4)
    parser.add_argument("--repeat-action-probability", type=float, default=0.25)
    parser.add_argument("--num-threads", type=int, default=0, help="0 = auto")
    parser.add_argument("--frames-per-batch", type=int, default=None)
    parser.add_argument("--backend", default="ale_vector", choices=["ale_vector", "gymnasium"])
    parser.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="interleaved (a, b) measurements; the medians are reported",
    )
    args = parser.parse_args(argv)

    import logging
    import warnings

    import torch

    torch.set_num_threads(1)
    warnings.filterwarnings("ignore")
    logging.getLogger("torchrl").setLevel(logging.WARNING)

    raw, wrapped = [], []
    for _ in range(args.repeats):
        raw.append(
            raw_ale_rate(
                args.num_envs,
                args.frameskip,
                args.repeat_action_probability,
                max(1, args.steps // args.num_envs),
                num_threads=args.num_threads,
            )
        )
        wrapped.append(
            collector_rate(
                args.num_envs,
                args.steps,
                frameskip=args.frameskip,
                repeat_action_probability=args.repeat_action_probability,
                num_threads=args.num_threads,
                frames_per_batch=args.frames_per_batch,
                backend=args.backend,
            )
        )
    a, b = statistics.median(raw), statistics.median(wrapped)
    fmt = ", ".join
    print(machine_line())
    print(
        f"num_envs={args.num_envs} frameskip={args.frameskip} "
        f"repeat_action_probability={args.repeat_action_probability} "
        f"num_threads={args.num_threads or 'auto'} backend={args.backend}"
    )
    print(f"(a) raw ALE vector env      : {a:8.0f} agent steps/s  [{fmt(f'{x:.0f}' for x in raw)}]")
    print(f"(b) make_pong_env+Collector : {b:8.0f} agent steps/s  [{fmt(f'{x:.0f}' for x in wrapped)}]")
    print(f"ratio b/a                   : {b / a:8.2f}")


if __name__ == "__main__":
    main()

"""REINFORCE Pong throughput: training agent steps/s next to the raw env rate, and peak memory.

In one run: (1) the raw native ALE vector env (same env count, frameskip and sticky
actions as the training env) stepping random actions, no learning; (2) ``train.py
env=pong`` (Karpathy's recipe: 80x80 difference frames, 6400-200-1 net, batches of 10
whole episodes, RMSprop) for ``--frames`` agent steps in a child process; (3) the raw
rate again. Prints the training rate as a ratio of the mean raw rate, and the child's
peak resident memory. Goal: ratio >= 0.6, peak < 3 GB.

    python benchmarks/reinforce_pong_throughput.py [--num-envs 16] [--frames 100000]
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks import logged_precision  # noqa: E402
from benchmarks.pong_raw_rate import raw_ale_rate  # noqa: E402
from pg_modules.modules.precision import machine_line  # noqa: E402


def training_rate(num_envs: int, frames: int, out: Path, overrides: list[str]) -> tuple[float, float, float, str]:
    """(agent steps/s of the training loop, wall seconds, peak RSS in GB, the precision its log names) of one train.py run."""
    cmd = [
        sys.executable,
        str(ROOT / "train.py"),
        "env=pong",
        f"env.num_envs={num_envs}",
        f"total_frames={frames}",
        "eval.interval_frames=0",
        "eval.episodes=1",
        "eval.max_steps=1",
        "checkpoint.interval_frames=0",
        "logger.progress_bar=false",
        f"hydra.run.dir={out}",
        *overrides,
    ]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    fps = np.loadtxt(out / "logs" / "scalars" / "train" / "fps.csv", delimiter=",", ndmin=2)
    peak_gb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024**2  # KB on Linux
    return float(fps[-1, 1]), wall, peak_gb, logged_precision(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--frames", type=int, default=100_000, help="agent steps of training to time")
    parser.add_argument("--raw-seconds", type=float, default=20.0)
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides for the training run, e.g. threads=2")
    args = parser.parse_args()

    raw_before = raw_ale_rate(args.num_envs, 4, 0.25, args.raw_seconds)
    with tempfile.TemporaryDirectory() as tmp:
        train, wall, peak_gb, precision = training_rate(args.num_envs, args.frames, Path(tmp) / "run", args.overrides)
    raw_after = raw_ale_rate(args.num_envs, 4, 0.25, args.raw_seconds)
    raw = (raw_before + raw_after) / 2
    # the training child runs its config's torch threads (1, or a threads= override; 0: torch's default,
    # as here): this process takes the same count, so that the machine line shows it
    threads = next((int(o.split("=", 1)[1]) for o in reversed(args.overrides) if o.startswith("threads=")), 1)
    if threads:
        torch.set_num_threads(threads)
    print(machine_line())
    print(
        f"raw ALE vector env, {args.num_envs} envs, random actions: {raw_before:.0f} / {raw_after:.0f} agent steps/s (before / after)"
    )
    print(
        f"REINFORCE training, {args.num_envs} envs, {precision}: {train:.0f} agent steps/s "
        f"({args.frames} steps, {wall:.0f} s with start-up)"
    )
    print(f"ratio training / raw: {train / raw:.2f} (goal >= 0.60)")
    print(f"peak memory of the training process: {peak_gb:.2f} GB (goal < 3 GB)")
    print(f"training overrides: {' '.join(args.overrides) or 'none'}")


if __name__ == "__main__":
    main()

"""Two sweep jobs side by side (hydra/launcher=joblib, each pinned to its own core) against the
same two jobs in turn (Hydra's basic launcher), measured in the same run.

    python benchmarks/sweep_parallel.py [--frames 60000] [--algo a2c] [--env cartpole]

Prints each job's training frames/s (its own ``train/fps``), the sweeps' wall times, and the
ratios: per-job frames/s side by side against in turn (goal: about 1, the jobs do not slow each
other), and the sweep's wall time side by side against in turn (goal: well under 1). Needs 2 free
cores (nothing else running) and ``pip install -e ".[sweeps]"``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
try:
    import pg_modules  # noqa: F401
except ImportError:  # run from a checkout: python benchmarks/sweep_parallel.py
    sys.path.insert(0, str(ROOT))

from pg_modules.modules.precision import machine_line  # noqa: E402


def run_sweep(folder: Path, launcher: list[str], common: list[str]) -> tuple[float, list[float]]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "train.py", "-m", *launcher, *common, f"hydra.sweep.dir={folder}"],
        cwd=ROOT,
        check=True,
        env=env,
        capture_output=True,
    )
    wall = time.perf_counter() - start
    rates = []
    for job in sorted(folder.glob("[0-9]*_*")):
        fps = np.loadtxt(job / "logs" / "scalars" / "train" / "fps.csv", delimiter=",", ndmin=2)
        rates.append(float(fps[-1, 1]))
    return wall, rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60000)
    parser.add_argument("--algo", default="a2c")
    parser.add_argument("--env", default="cartpole")
    args = parser.parse_args()
    cores = len(os.sched_getaffinity(0))
    if cores < 2:
        sys.exit(f"sweep_parallel: needs 2 usable cores, this process has {cores}")
    common = [
        f"algo={args.algo}",
        f"env={args.env}",
        "seed=0,1",
        f"total_frames={args.frames}",
        "eval.interval_frames=0",
        "eval.stop_when_solved=false",
        "logger.progress_bar=false",
        "checkpoint.interval_frames=0",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        in_turn = run_sweep(Path(tmp) / "basic", [], common)
        side_by_side = run_sweep(Path(tmp) / "joblib", ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"], common)
    # every job runs its config's 1 torch thread (threads: 1, set by the trainer after a joblib job's
    # pinning): this process takes the same count, so that the machine line shows it
    torch.set_num_threads(1)
    print(machine_line())
    for name, (wall, rates) in (("in turn (basic)", in_turn), ("side by side (joblib, pinned)", side_by_side)):
        print(f"{name:32s} sweep wall {wall:6.1f} s, jobs' frames/s {', '.join(f'{r:,.0f}' for r in rates)}")
    print(f"per-job frames/s, side by side / in turn: {np.mean(side_by_side[1]) / np.mean(in_turn[1]):.2f}")
    print(f"sweep wall time, side by side / in turn:  {side_by_side[0] / in_turn[0]:.2f}")


if __name__ == "__main__":
    main()

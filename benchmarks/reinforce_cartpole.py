"""REINFORCE on CartPole-v1: env steps until the deterministic evaluation first averages 475.

Runs ``train.py`` (the real CLI) once per seed, evaluation every 5k frames over 10
episodes, and reads each run's ``eval/reward_mean`` CSV. Goal: median <= 100k steps,
every seed solved within 300k.

    python benchmarks/reinforce_cartpole.py --seeds 0 1 2 3 4 [--jobs 2] [override ...]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
THRESHOLD = 475.0
BUDGET = 300_000


def run_seed(seed: int, out: Path, overrides: list[str]) -> dict:
    run_dir = out / f"seed{seed}"
    cmd = [
        sys.executable, str(ROOT / "train.py"), f"seed={seed}", f"total_frames={BUDGET}",
        "eval.interval_frames=5000", "eval.episodes=10", "eval.stop_when_solved=true",
        "logger.progress_bar=false", f"hydra.run.dir={run_dir}", *overrides,
    ]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={"OMP_NUM_THREADS": "1", **__import__("os").environ})
    wall = time.perf_counter() - start
    evals = np.loadtxt(run_dir / "logs" / "scalars" / "eval" / "reward_mean.csv", delimiter=",", ndmin=2)
    solved = evals[evals[:, 1] >= THRESHOLD]
    frames = np.loadtxt(run_dir / "logs" / "scalars" / "train" / "fps.csv", delimiter=",", ndmin=2)
    return {
        "seed": seed,
        "solved_at": int(solved[0, 0]) if len(solved) else None,
        "best_eval": float(evals[:, 1].max()),
        "frames": int(frames[-1, 0]),
        "wall_s": wall,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--jobs", type=int, default=2, help="runs in parallel (one torch thread each)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "runs" / "reinforce_cartpole")
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides, e.g. optim.lr=0.005")
    args = parser.parse_args()
    with ThreadPoolExecutor(args.jobs) as pool:
        results = list(pool.map(lambda s: run_seed(s, args.out, args.overrides), args.seeds))
    for r in results:
        print(f"seed {r['seed']}: solved at {r['solved_at']} steps (best eval {r['best_eval']:.1f}, "
              f"{r['frames']} frames in {r['wall_s']:.0f} s, {r['frames'] / r['wall_s']:.0f} frames/s wall)")
    steps = [r["solved_at"] if r["solved_at"] is not None else float("inf") for r in results]
    median, worst = statistics.median(steps), max(steps)
    print(f"median steps to 475: {median:.0f} (goal <= 100000: {median / 100_000:.2f}x of goal)")
    print(f"worst seed: {worst:.0f} (goal <= {BUDGET}: {'met' if worst <= BUDGET else 'NOT met'})")


if __name__ == "__main__":
    main()

"""Learning benchmarks: env steps until the deterministic evaluation first reaches a threshold.

Runs ``train.py`` (the real CLI) once per seed and reads each run's
``eval/reward_mean`` CSV. Presets (the issues' goals: median over 5 seeds):

* ``reinforce_cartpole``: REINFORCE CartPole-v1, 475 within a median 100k (every seed within 300k);
* ``ppo_cartpole``: PPO CartPole-v1 (rl-zoo's tuned recipe), 500 within a median 30k;
* ``a2c_inverted_pendulum``: A2C InvertedPendulum-v5, 1000 within a median 100k;
* ``ddpg_pendulum``: DDPG Pendulum-v1 (rl-zoo's recipe), -160 within a median 20k;
* ``ddpg_inverted_pendulum``: DDPG InvertedPendulum-v5, 1000 within a median 100k.

    python benchmarks/learning.py ppo_cartpole --seeds 0 1 2 3 4 [--jobs 2] [override ...]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
try:
    import pg_modules  # noqa: F401
except ImportError:  # run from a checkout: python benchmarks/learning.py
    sys.path.insert(0, str(ROOT))

from pg_modules.modules.precision import machine_line  # noqa: E402

#: preset -> (overrides, threshold, median goal in steps, budget in steps)
PRESETS = {
    "reinforce_cartpole": (["algo=reinforce", "env=cartpole", "eval.interval_frames=5000"], 475.0, 100_000, 300_000),
    "ppo_cartpole": (["algo=ppo", "env=cartpole", "eval.interval_frames=2048"], 500.0, 30_000, 100_000),
    "a2c_inverted_pendulum": (["algo=a2c", "env=inverted_pendulum", "eval.interval_frames=5000"], 1000.0, 100_000, 200_000),
    "ddpg_pendulum": (["algo=ddpg", "env=pendulum", "eval.interval_frames=2000"], -160.0, 20_000, 20_000),
    "ddpg_inverted_pendulum": (["algo=ddpg", "env=inverted_pendulum", "eval.interval_frames=5000"], 1000.0, 100_000, 100_000),
}


def run_seed(seed: int, preset: str, out: Path, overrides: list[str]) -> dict:
    preset_overrides, threshold, _, budget = PRESETS[preset]
    run_dir = out / preset / f"seed{seed}"
    cmd = [
        sys.executable,
        str(ROOT / "train.py"),
        *preset_overrides,
        f"seed={seed}",
        f"total_frames={budget}",
        # stop at the preset's threshold, not the env's solved_reward (CartPole's 475 would stop a
        # 500 preset before it ever reaches 500)
        "eval.episodes=10",
        "eval.stop_when_solved=true",
        f"env.solved_reward={threshold:g}",
        "logger.progress_bar=false",
        f"hydra.run.dir={run_dir}",
        *overrides,
    ]
    # TorchRL's CSVLogger appends: a previous run's rows in the same folder would count as this run's
    shutil.rmtree(run_dir, ignore_errors=True)
    start = time.perf_counter()
    proc = subprocess.run(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env={"OMP_NUM_THREADS": "1", **os.environ}
    )
    wall = time.perf_counter() - start
    if proc.returncode != 0:  # e.g. a non-finite loss: the seed counts as not reached, with train.py's last line
        lines = [line for line in proc.stderr.strip().splitlines() if line.strip()]
        return {
            "seed": seed,
            "solved_at": None,
            "error": f"train.py exit {proc.returncode}: {lines[-1] if lines else ''}",
            "wall_s": wall,
        }
    evals = np.loadtxt(run_dir / "logs" / "scalars" / "eval" / "reward_mean.csv", delimiter=",", ndmin=2)
    solved = evals[evals[:, 1] >= threshold]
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
    parser.add_argument("preset", choices=sorted(PRESETS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--jobs", type=int, default=2, help="runs in parallel (one torch thread each)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "runs")
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides, e.g. optim.lr=0.005")
    args = parser.parse_intermixed_args()  # overrides may follow the options
    _, threshold, goal, budget = PRESETS[args.preset]
    # each run is a train.py child with its config's torch threads (conf/config.yaml: 1, or a threads=
    # override; 0: torch's default, 1 under the children's OMP_NUM_THREADS=1): this process takes the
    # same count, so that the machine line shows it
    threads = next((int(o.split("=", 1)[1]) for o in reversed(args.overrides) if o.startswith("threads=")), 1)
    torch.set_num_threads(threads or 1)
    with ThreadPoolExecutor(args.jobs) as pool:
        results = list(pool.map(lambda s: run_seed(s, args.preset, args.out, args.overrides), args.seeds))
    print(machine_line())
    for r in results:
        if "error" in r:
            print(f"seed {r['seed']}: failed after {r['wall_s']:.0f} s ({r['error']})")
            continue
        print(
            f"seed {r['seed']}: reached {threshold:g} at {r['solved_at']} steps (best eval {r['best_eval']:.1f}, "
            f"{r['frames']} frames in {r['wall_s']:.0f} s, {r['frames'] / r['wall_s']:.0f} frames/s wall)"
        )
    steps = [r["solved_at"] if r["solved_at"] is not None else float("inf") for r in results]
    median, worst = statistics.median(steps), max(steps)
    print(
        f"{args.preset}: median steps to {threshold:g}: {median:.0f} (goal <= {goal}: {'met' if median <= goal else 'NOT met'})"
    )
    print(f"worst seed: {worst:.0f} (budget {budget}: {'all reached' if worst <= budget else 'NOT all reached'})")


if __name__ == "__main__":
    main()

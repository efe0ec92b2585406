"""A run's kept checkpoints evaluated again: the deterministic policy (argmax, the training runs'
figure) against the sampled policy (what the agent plays while it trains, and what CleanRL's
published episodic returns measure), each on its own fresh episodes.

    taskset -c 0 python benchmarks/ppo_pong_reeval.py benchmarks/runs/ppo_pong/seed0_float32 [--episodes 20] [--seed 7]

Prints one row per checkpoint: agent steps, and per way of acting the mean +- std of the
episodes' raw game scores and how many of them are lost (score < 0), with the machine line.
A deterministic mean far below the sampled one, made of lost games beside won ones, says that
the low evaluations come from the argmax policy in a game without sticky actions rather than
from the learning collapsing.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf
from torchrl.envs import ExplorationType

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pg_modules.app.builders.envs import make_eval_env  # noqa: E402
from pg_modules.app.diagnostics.snapshots import load_snapshot  # noqa: E402
from pg_modules.app.trainers.checkpoint import load_checkpoint  # noqa: E402
from pg_modules.app.trainers.evaluation import evaluate  # noqa: E402
from pg_modules.modules.precision import machine_line  # noqa: E402

WAYS = {"deterministic": ExplorationType.DETERMINISTIC, "sampled": ExplorationType.RANDOM}


def checkpoints(run: Path) -> list[tuple[int, Path]]:
    """The run's ``checkpoint-<agent steps>.pt`` files, oldest first."""
    found = [(int(m.group(1)), p) for p in run.glob("checkpoint-*.pt") if (m := re.fullmatch(r"checkpoint-(\d+)\.pt", p.name))]
    return sorted(found)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="run folders holding checkpoint-<steps>.pt files")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per checkpoint and way of acting")
    parser.add_argument(
        "--seed", type=int, default=7, help="the evaluation envs' seed (the runs' own evaluations use seed + 1,000,003)"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(machine_line())
    print(
        f"{args.episodes} episodes per checkpoint and way of acting, eval env seed {args.seed}; raw game score, mean +- std (games lost)"
    )
    for run in args.runs:
        print(f"\n{run}")
        for steps, path in checkpoints(run):
            saved = load_checkpoint(path, map_location="cpu")
            cfg = OmegaConf.create(saved["config"])
            env = make_eval_env(cfg.env, None, seed=args.seed, num_envs=args.episodes)
            actor, _ = load_snapshot(saved, env, where=str(path))
            row, start = [f"  {steps:>9,} agent steps ({saved.get('precision', 'float32')})"], time.perf_counter()
            for name, way in WAYS.items():
                scores = evaluate(env, actor, cfg.eval.max_steps, exploration=way)
                lost = int((scores < 0).sum())
                row.append(f"{name} {scores.mean():+6.1f} +- {scores.std():4.1f} ({lost:2d} lost)")
            env.close()
            print("   ".join(row) + f"   [{time.perf_counter() - start:.0f} s]", flush=True)


if __name__ == "__main__":
    main()

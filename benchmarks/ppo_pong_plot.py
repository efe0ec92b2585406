"""The PPO Pong curves of ``benchmarks/ppo_pong.sh`` run folders, against agent steps and wall time.

Draws, for each run (one colour each: the bfloat16 and float32 pair, say), the 10-episode
deterministic evaluations (mean +- std) and the training episodes, the goal (+18 within 2.5M
agent steps, every later evaluation >= +15) and CleanRL's published final score (20.36 +- 0.20
after 10M agent steps), and prints each run's goal figures:

    python benchmarks/ppo_pong_plot.py benchmarks/runs/ppo_pong/seed0_bfloat16 benchmarks/runs/ppo_pong/seed0_float32 \
        [--out docs/ppo_pong.png]

A run's label is its folder's name.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

CLEANRL_FINAL = (20.36, 0.20)  # CleanRL's ppo_atari on PongNoFrameskip-v4, 10M agent steps
GOAL, FLOOR, BUDGET = 18.0, 15.0, 2_500_000


def load(run: Path, name: str) -> np.ndarray:
    return np.loadtxt(run / "logs" / "scalars" / f"{name}.csv", delimiter=",", ndmin=2)


def summary(evals: np.ndarray, walls: np.ndarray) -> str:
    reached = np.flatnonzero((evals[:, 1] >= GOAL) & (evals[:, 0] <= BUDGET))
    lines = [
        f"evaluations: {len(evals)}, last {evals[-1, 1]:+.1f} at {int(evals[-1, 0]):,} agent steps, best {evals[:, 1].max():+.1f}"
    ]
    if len(reached) == 0:
        lines.append(f"goal not reached: no evaluation >= +{GOAL:.0f} within {BUDGET:,} agent steps")
    else:
        first = reached[0]
        later = evals[first + 1 :, 1]
        floor = f"{later.min():+.1f}" if len(later) else "none yet"
        lines.append(
            f"first evaluation >= +{GOAL:.0f}: {evals[first, 1]:+.1f} at {int(evals[first, 0]):,} agent steps "
            f"({walls[first, 1] / 60:.0f} min of training); lowest later evaluation: {floor} (goal >= +{FLOOR:.0f})"
        )
    return "\n".join(lines)


COLOURS = ("tab:green", "tab:purple", "tab:brown", "tab:cyan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, default=Path("docs/ppo_pong.png"))
    parser.add_argument("--title", default="PPO on Pong, CleanRL's ppo_atari recipe")
    args = parser.parse_args()
    figure, axes = plt.subplots(1, 2, figsize=(12, 4.6), sharey=True)
    for run, colour in zip(args.runs, COLOURS, strict=False):
        evals, stds, walls = load(run, "eval/reward_mean"), load(run, "eval/reward_std"), load(run, "eval/wall_time")
        episodes, train_walls = load(run, "train/episode_reward"), load(run, "train/wall_time")
        episode_minutes = np.interp(episodes[:, 0], train_walls[:, 0], train_walls[:, 1]) / 60
        for ax, x_eval, x_train in (
            (axes[0], evals[:, 0] / 1e6, episodes[:, 0] / 1e6),
            (axes[1], walls[:, 1] / 60, episode_minutes),
        ):
            ax.plot(x_train, episodes[:, 1], color=colour, alpha=0.15, lw=0.8)
            ax.errorbar(
                x_eval,
                evals[:, 1],
                yerr=stds[:, 1],
                color=colour,
                marker="o",
                ms=4,
                capsize=2,
                label=f"{run.name}: evaluation (10 episodes); faint: training episodes",
            )
        print(f"{run}:\n{summary(evals, walls)}")
    for ax, label in zip(
        axes, ("agent steps (millions; 4 emulator frames each)", "training wall time (minutes, one core)"), strict=True
    ):
        ax.axhline(GOAL, color="tab:red", ls="--", lw=1, label=f"goal +{GOAL:.0f}")
        ax.axhline(FLOOR, color="tab:orange", ls=":", lw=1, label=f"no later evaluation below +{FLOOR:.0f}")
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].axvline(BUDGET / 1e6, color="grey", lw=0.8)
    axes[0].set_ylabel("episode reward (raw game score)")
    axes[0].set_title(f"CleanRL's final: {CLEANRL_FINAL[0]} +- {CLEANRL_FINAL[1]} at 10M agent steps", fontsize=9)
    axes[1].legend(loc="lower right", fontsize=7)
    figure.suptitle(args.title)
    figure.tight_layout()
    figure.savefig(args.out, dpi=100)
    print(f"curve: {args.out}")


if __name__ == "__main__":
    main()

"""REINFORCE Pong (``train.py algo=reinforce env=pong``) against Karpathy's 2016 numpy script.

Reads our run folder's TorchRL CSV logs (``<run>/logs/scalars/train/running_reward.csv``
and ``.../train/wall_time.csv``, ``frames,value`` rows; the frames of a running-reward row
are mapped to wall time by interpolating the wall-time rows) and the CSV of
``benchmarks/karpathy_pg_pong.py`` (``wall_seconds,episodes,agent_steps,episode_reward,
running_reward``), and draws the running reward (EMA 0.99 of the episode reward, in both)
against wall-clock minutes, and beside it against agent steps. Both clocks start when
training starts (imports and env creation left out). Prints the running reward
of both at 5, 10, 15, 20, 25 minutes and their agent steps/s. Either run may be the
shorter one (or still going): the table says "-" past a run's end.

    python benchmarks/reinforce_pong_vs_2016.py \\
        --ours benchmarks/runs/reinforce_pong_2016cmp/ours \\
        --numpy benchmarks/runs/reinforce_pong_2016cmp/karpathy_2016/log.csv \\
        --note "each pinned to one core of a 2-core CPU" --png docs/reinforce_pong_vs_2016.png

``benchmarks/reinforce_pong_vs_2016.sh`` runs both side by side and then this script.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
try:
    import pg_modules  # noqa: F401
except ImportError:  # run from a checkout: python benchmarks/reinforce_pong_vs_2016.py
    sys.path.insert(0, str(ROOT))

from pg_modules.modules.precision import machine_line  # noqa: E402

MARKS_MINUTES = (5, 10, 15, 20, 25)


def _read_scalar(path: Path) -> np.ndarray:
    """``[rows, (frames, value)]`` of a TorchRL CSVLogger scalar file (no header); empty if missing."""
    if not path.exists() or path.stat().st_size == 0:
        return np.zeros((0, 2))
    # a killed run may leave a partial last line: keep the well-formed rows only
    rows = []
    for line in path.read_text().splitlines():
        parts = line.split(",")
        if len(parts) == 2:
            try:
                rows.append((float(parts[0]), float(parts[1])))
            except ValueError:
                pass
    return np.array(rows, dtype=float).reshape(-1, 2)


def read_ours(run_dir: Path) -> dict[str, np.ndarray]:
    """Our run: running reward against agent steps (frames) and wall seconds."""
    scalars = run_dir / "logs" / "scalars" / "train"
    running = _read_scalar(scalars / "running_reward.csv")
    clock = _read_scalar(scalars / "wall_time.csv")
    if len(clock) == 0:
        print(f"warning: no train/wall_time rows in {scalars} (no update logged yet?)", file=sys.stderr)
        clock = np.zeros((1, 2))
    # wall time of each running-reward row: interpolated over the (frames, wall seconds) rows
    # (logged at the same updates; np.interp also covers a row written just past the last clock row)
    wall = np.interp(running[:, 0], clock[:, 0], clock[:, 1]) if len(running) else np.zeros(0)
    return {
        "steps": running[:, 0],
        "wall": wall,
        "running": running[:, 1],
        "end_steps": float(clock[-1, 0]),
        "end_wall": float(clock[-1, 1]),
    }


def read_numpy(csv: Path) -> dict[str, np.ndarray]:
    """The 2016 script's log: one row per episode."""
    rows = []
    lines = csv.read_text().splitlines()[1:] if csv.exists() else []  # header first
    if not lines:
        print(f"warning: no episode logged in {csv}", file=sys.stderr)
    for line in lines:
        parts = line.split(",")
        if len(parts) == 5:
            try:
                rows.append(tuple(float(p) for p in parts))
            except ValueError:
                pass
    data = np.array(rows, dtype=float).reshape(-1, 5)
    return {
        "steps": data[:, 2],
        "wall": data[:, 0],
        "running": data[:, 4],
        "end_steps": float(data[-1, 2]) if len(data) else 0.0,
        "end_wall": float(data[-1, 0]) if len(data) else 0.0,
    }


def value_at(run: dict, seconds: float) -> float | None:
    """Running reward of the last row at or before ``seconds``; None past the run's end or before its first row."""
    if len(run["wall"]) == 0 or seconds > run["end_wall"] + 1e-9:
        return None
    i = np.searchsorted(run["wall"], seconds, side="right") - 1
    return float(run["running"][i]) if i >= 0 else None


def _ours_label(run_dir: Path) -> str:
    """Label of our run, with ``env.num_envs`` from the config Hydra saved in its folder when readable."""
    try:
        from omegaconf import OmegaConf

        return f"pg_modules (TorchRL, {OmegaConf.load(run_dir / '.hydra' / 'config.yaml').env.num_envs} envs)"
    except Exception:  # noqa: BLE001 - only a label
        return "pg_modules (TorchRL)"


def steps_per_second(run: dict) -> float:
    return run["end_steps"] / run["end_wall"] if run["end_wall"] > 0 else float("nan")


def plot(ours: dict, numpy_run: dict, png: Path, note: str, labels: tuple[str, str]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (by_time, by_steps) = plt.subplots(1, 2, figsize=(12, 4.5))
    for run, label, color in ((ours, labels[0], "C0"), (numpy_run, labels[1], "C3")):
        rate = steps_per_second(run)
        full = f"{label} ({rate:,.0f} agent steps/s)"
        if len(run["running"]) == 0:
            continue
        by_time.plot(run["wall"] / 60, run["running"], color=color, label=full)
        by_steps.plot(run["steps"], run["running"], color=color, label=full)
    by_time.set_xlabel("wall-clock time (minutes)")
    by_steps.set_xlabel("agent steps (x4 emulator frames)")
    for ax in (by_time, by_steps):
        ax.set_ylabel("running reward (EMA 0.99 of episode reward)")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=9)
    title = "REINFORCE on Pong from pixels (Karpathy's recipe): pg_modules vs the 2016 numpy script"
    fig.suptitle(f"{title}\n{note}" if note else title, fontsize=11)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return png


def table(ours: dict, numpy_run: dict, labels: tuple[str, str], marks=MARKS_MINUTES) -> str:
    def fmt(x):
        return "-" if x is None else f"{x:.2f}"

    width = max(len(label) for label in labels) + 2
    lines = [f"{'minutes':>8}  {labels[0]:>{width}}  {labels[1]:>{width}}"]
    for m in marks:
        lines.append(f"{m:>8g}  {fmt(value_at(ours, 60 * m)):>{width}}  {fmt(value_at(numpy_run, 60 * m)):>{width}}")
    lines.append(
        f"{'end':>8}  {fmt(ours['running'][-1] if len(ours['running']) else None):>{width}}  "
        f"{fmt(numpy_run['running'][-1] if len(numpy_run['running']) else None):>{width}}"
    )
    lines.append(f"{'min run':>8}  {ours['end_wall'] / 60:>{width}.1f}  {numpy_run['end_wall'] / 60:>{width}.1f}")
    lines.append(f"{'steps/s':>8}  {steps_per_second(ours):>{width},.0f}  {steps_per_second(numpy_run):>{width},.0f}")
    lines.append(f"{'steps':>8}  {ours['end_steps']:>{width},.0f}  {numpy_run['end_steps']:>{width},.0f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ours", type=Path, default=ROOT / "benchmarks/runs/reinforce_pong_2016cmp/ours", help="our run folder")
    parser.add_argument(
        "--numpy",
        type=Path,
        default=ROOT / "benchmarks/runs/reinforce_pong_2016cmp/karpathy_2016/log.csv",
        help="log of benchmarks/karpathy_pg_pong.py",
    )
    parser.add_argument("--png", type=Path, default=ROOT / "docs/reinforce_pong_vs_2016.png")
    parser.add_argument("--note", default="", help="hardware note for the title, e.g. 'each pinned to one core of a 2-core CPU'")
    parser.add_argument("--marks", default="5,10,15,20,25", help="minutes at which the table reads both runs")
    parser.add_argument("--ours-label", default=None, help="default: pg_modules (TorchRL, <env.num_envs> envs)")
    parser.add_argument("--numpy-label", default="2016 numpy pg-pong.py (1 env)")
    args = parser.parse_args(argv)

    ours, numpy_run = read_ours(args.ours), read_numpy(args.numpy)
    labels = (args.ours_label or _ours_label(args.ours), args.numpy_label)
    png = plot(ours, numpy_run, args.png, args.note, labels)
    print(machine_line())  # this machine's: run it where both runs ran (reinforce_pong_vs_2016.sh does)
    print("running reward at wall-clock minutes (- : the run had ended or not yet logged)")
    print(table(ours, numpy_run, labels, [float(m) for m in args.marks.split(",")]))
    print(f"figure: {png}")


if __name__ == "__main__":
    main()

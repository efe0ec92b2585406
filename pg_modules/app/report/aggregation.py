"""A report's numbers: one row per group of runs, and each group's learning curve on a common grid.

Example:
    >>> from pathlib import Path
    >>> run = Run(Path("a"), ["algo=a2c"], seed=0, frames=np.array([0.0, 10.0]), rewards=np.array([1.0, 3.0]))
    >>> aggregate([run], reps=10)[0]["reward_mean"], group_curves([run], reps=10)[("algo=a2c",)]["mean"].tolist()
    (3.0, [1.0, 3.0])
"""

from __future__ import annotations

import math

import numpy as np

from pg_modules.app.report.discovery import Run, group_label, group_runs, short_labels
from pg_modules.app.report.statistics import REPS, SEED, bootstrap_ci, curve_band, iqm, mean_of

__all__ = ["CSV_COLUMNS", "CURVE_POINTS", "aggregate", "group_curves"]

#: the columns of ``report.csv``, one row per group (``reward_*``: the final evaluation reward;
#: ``*_ci_low``/``*_ci_high``: the 95% bootstrap interval; ``frames_mean``: frames reached,
#: mean over runs; ``wall_time_min_mean``: training wall time in minutes, mean over runs)
CSV_COLUMNS = (
    "group",
    "label",
    "runs",
    "failed",
    "seeds",
    "reward_mean",
    "reward_mean_ci_low",
    "reward_mean_ci_high",
    "reward_iqm",
    "reward_iqm_ci_low",
    "reward_iqm_ci_high",
    "frames_mean",
    "wall_time_min_mean",
)

#: the most points of a learning curve's common grid
CURVE_POINTS = 500


def aggregate(runs: list[Run], reps: int = REPS, seed: int = SEED) -> list[dict]:
    """One row per group (the columns of :data:`CSV_COLUMNS`): runs and failed runs, seeds,
    the final evaluation reward's mean and IQM over the group's successful runs with their 95%
    bootstrap intervals (each group from ``seed``), frames reached and wall time (means).

    Example:
        >>> from pathlib import Path
        >>> runs = [Run(Path(f"r{i}"), ["algo=a2c", f"seed={i}"], seed=i, frames=np.array([1000.0]),
        ...             rewards=np.array([float(r)]), wall_times=np.array([60.0])) for i, r in enumerate([10, 20, 30])]
        >>> row = aggregate(runs + [Run(Path("bad"), ["algo=a2c"], failed=True, reason="no eval rows")])[0]
        >>> row["group"], row["runs"], row["failed"], row["seeds"], row["reward_mean"], row["reward_iqm"], row["wall_time_min_mean"]
        ('algo=a2c', 3, 1, '0;1;2', 20.0, 20.0, 1.0)
    """
    groups = group_runs(runs)
    labels, _ = short_labels(groups)
    rows = []
    for key, members in groups.items():
        good = [run for run in members if not run.failed]
        finals = np.array([run.final_reward for run in good])
        walls = np.array([run.final_wall_time for run in good])
        walls = walls[~np.isnan(walls)]
        nan = math.nan
        rows.append(
            {
                "group": group_label(key),
                "label": labels[key],
                "runs": len(good),
                "failed": len(members) - len(good),
                "seeds": ";".join(str(run.seed) for run in good),
                "reward_mean": float(finals.mean()) if len(good) else nan,
                **dict(
                    zip(
                        ("reward_mean_ci_low", "reward_mean_ci_high"), bootstrap_ci(finals, mean_of, reps, seed=seed), strict=True
                    )
                ),
                "reward_iqm": iqm(finals) if len(good) else nan,
                **dict(zip(("reward_iqm_ci_low", "reward_iqm_ci_high"), bootstrap_ci(finals, iqm, reps, seed=seed), strict=True)),
                "frames_mean": float(np.mean([run.final_frames for run in good])) if len(good) else nan,
                "wall_time_min_mean": float(walls.mean() / 60) if len(walls) else nan,
            }
        )
    return rows


def _grid(xs: list[np.ndarray]) -> np.ndarray:
    """The common grid of a group's curves: the union of its runs' x values (at most
    :data:`CURVE_POINTS`, else evenly spaced over their range)."""
    union = np.unique(np.concatenate(xs))
    if len(union) <= CURVE_POINTS:
        return union
    return np.linspace(union[0], union[-1], CURVE_POINTS)


def _on_grid(x: np.ndarray, y: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """``y(x)`` linearly interpolated onto ``grid``, NaN outside the run's own range (the last
    value of a repeated x wins)."""
    order = np.argsort(x, kind="stable")
    x, y = x[order], y[order]
    last = np.r_[x[1:] != x[:-1], True]
    x, y = x[last], y[last]
    values = np.interp(grid, x, y)
    values[(grid < x[0]) | (grid > x[-1])] = np.nan
    return values


def group_curves(runs: list[Run], axis: str = "frames", reps: int = REPS, seed: int = SEED) -> dict[tuple[str, ...], dict]:
    """Per group, the evaluation reward on a common grid: ``{"x", "mean", "low", "high", "runs"}``.

    ``axis`` is ``"frames"`` (env frames) or ``"wall_time"`` (training minutes). Each successful
    run is interpolated onto the union of the group's x values, within its own range only;
    :func:`curve_band` gives the mean and the 95% bootstrap band over the runs covering a point.
    Runs without wall times are left out of ``"wall_time"``; a group with no run is left out.

    Example:
        >>> from pathlib import Path
        >>> runs = [Run(Path("a"), frames=np.array([0.0, 10.0]), rewards=np.array([0.0, 10.0])),
        ...         Run(Path("b"), frames=np.array([0.0, 5.0]), rewards=np.array([2.0, 4.0]))]
        >>> curve = group_curves(runs, reps=100)[()]
        >>> curve["x"].tolist(), curve["mean"].tolist()
        ([0.0, 5.0, 10.0], [1.0, 4.5, 10.0])
    """
    curves = {}
    for key, members in group_runs(runs).items():
        good = [run for run in members if not run.failed]
        if axis == "frames":
            pairs = [(run.frames, run.rewards) for run in good]
        elif axis == "wall_time":
            pairs = [(run.wall_times / 60, run.rewards) for run in good if run.wall_times is not None]
        else:
            raise ValueError(f"axis = {axis!r}: must be 'frames' or 'wall_time'")
        if not pairs:
            continue
        grid = _grid([x for x, _ in pairs])
        values = np.stack([_on_grid(x, y, grid) for x, y in pairs])
        mean, low, high = curve_band(values, reps=reps, seed=seed)
        curves[key] = {"x": grid, "mean": mean, "low": low, "high": high, "runs": len(pairs)}
    return curves

"""The learning curves of a report: per group the mean evaluation reward and its 95% bootstrap band.

Example:
    >>> import numpy as np
    >>> fig = plot_curves([Run(Path("a"), frames=np.array([0.0, 1.0]), rewards=np.array([1.0, 2.0]))], reps=10)
    >>> len(fig.axes)
    2
"""

from __future__ import annotations

from pathlib import Path

from pg_modules.app.report.aggregation import group_curves
from pg_modules.app.report.discovery import Run, group_runs, short_labels
from pg_modules.app.report.statistics import REPS, SEED

__all__ = ["plot_curves"]


def plot_curves(runs: list[Run], path: str | Path | None = None, reps: int = REPS, seed: int = SEED, title: str = ""):
    """Two panels, the evaluation reward against env frames and against training wall time
    (minutes): per group a mean line (labelled with the group's distinguishing overrides) and
    its 95% bootstrap band. Saves to ``path`` when given; returns the matplotlib Figure (its
    axes' lines are the group means, in group order).

    Example:
        >>> import numpy as np
        >>> fig = plot_curves([Run(Path("a"), frames=np.array([0.0, 1.0]), rewards=np.array([1.0, 2.0]))], reps=10)
        >>> [len(ax.get_lines()) for ax in fig.axes], fig.axes[0].get_lines()[0].get_ydata().tolist()
        ([1, 0], [1.0, 2.0])
    """
    import matplotlib
    from matplotlib.figure import Figure  # no pyplot: no global figure, the caller's backend untouched

    labels, _ = short_labels(group_runs(runs))
    fig = Figure(figsize=(13, 4.5))
    axes = fig.subplots(1, 2)
    colors = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    color_of = {key: colors[index % len(colors)] for index, key in enumerate(labels)}
    for ax, axis, xlabel in zip(axes, ("frames", "wall_time"), ("env frames", "training wall time (minutes)"), strict=True):
        for key, curve in group_curves(runs, axis, reps=reps, seed=seed).items():
            color = color_of[key]
            ax.plot(curve["x"], curve["mean"], color=color, label=f"{labels[key]} (n={curve['runs']})")
            ax.fill_between(curve["x"], curve["low"], curve["high"], color=color, alpha=0.2, linewidth=0)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("eval reward (mean, 95% CI)")
        ax.grid(alpha=0.3)
        if ax.get_lines():
            ax.legend(fontsize="small")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=100)
    return fig

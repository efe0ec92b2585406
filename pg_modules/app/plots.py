"""The learning curve of one run folder.

Example:
    >>> import tempfile
    >>> plot_run(tempfile.mkdtemp()) is None  # nothing logged yet
    True
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pg_modules.app.run_folder import LEARNING_CURVE, read_scalar_csv, scalar_path

__all__ = ["LEARNING_CURVES", "plot_run"]

#: the scalars :func:`plot_run` draws, and their legend labels
LEARNING_CURVES = {
    "train/episode_reward": "train episode reward",
    "train/running_reward": "running reward (EMA 0.99)",
    "eval/reward_mean": "eval (deterministic)",
}


def plot_run(run_dir: str | Path, title: str = "") -> Path | None:
    """Draws the learning curve of one run folder to ``<run_dir>/learning_curve.png``.

    The training episode reward, the running reward and the deterministic evaluation
    (:data:`LEARNING_CURVES`) against env frames, and beside it against training wall time
    (``train/wall_time``, resumes included) when the run logged it.

    Args:
        run_dir: the run folder.
        title: the figure's title.

    Returns:
        The image's path, or ``None`` when none of the curves was logged.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    curves = LEARNING_CURVES
    data = {name: read_scalar_csv(scalar_path(run_dir, name)) for name in (*curves, "train/wall_time")}
    if all(data[name] is None for name in curves):
        return None
    clock = data["train/wall_time"]
    fig, axes = plt.subplots(1, 2 if clock is not None else 1, figsize=(12 if clock is not None else 7, 4), squeeze=False)
    for name, label in curves.items():
        curve = data[name]
        if curve is None:
            continue
        frames, values = curve[:, 0], curve[:, 1]
        style = dict(label=label, marker="o" if name.startswith("eval") else None)
        axes[0, 0].plot(frames, values, **style)
        if clock is not None:  # each value at the wall time its frame count was reached
            axes[0, 1].plot(np.interp(frames, clock[:, 0], clock[:, 1]) / 60, values, **style)
    axes[0, 0].set_xlabel("env frames")
    if clock is not None:
        axes[0, 1].set_xlabel("training wall time (minutes)")
    for ax in axes[0]:
        ax.set_ylabel("episode reward")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(title)
    out = run_dir / LEARNING_CURVE
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out

"""The statistics of a report, as rliable's (Agarwal et al., 2021): the interquartile mean and
percentile intervals of a stratified bootstrap over runs, from a fixed RNG seed.

Example:
    >>> iqm([1, 2, 3, 4, 100])
    3.0
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

__all__ = ["REPS", "SEED", "iqm", "mean_of", "bootstrap_ci", "curve_band"]

#: bootstrap resamples (rliable's default is 50,000; 2,000 keeps a report instant)
REPS = 2000
#: the bootstrap's RNG seed
SEED = 0


def iqm(x, axis=None) -> float | np.ndarray:
    """Interquartile mean: the mean of the middle 50% (rliable's ``aggregate_iqm``,
    ``scipy.stats.trim_mean(x, 0.25)``), over all values or along ``axis``.

    Example:
        >>> iqm([1, 2, 3, 4, 100])
        3.0
    """
    result = stats.trim_mean(np.asarray(x, dtype=float), 0.25, axis=axis)
    return float(result) if np.ndim(result) == 0 else result


def mean_of(x, axis=None):
    """Returns the mean over all values or along ``axis`` (:func:`bootstrap_ci`'s default statistic).

    Example:
        >>> float(mean_of([1, 2, 6]))
        3.0
    """
    return np.mean(x, axis=axis)


def bootstrap_ci(x, statistic=mean_of, reps: int = REPS, confidence: float = 0.95, seed: int = SEED) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of ``statistic`` over runs, as rliable's
    ``get_interval_estimates`` (``method="percentile"``).

    ``x`` is ``[runs]`` or ``[runs, tasks]``; the bootstrap is stratified like rliable's: each
    resample draws ``runs`` runs with replacement within every task (column) and applies
    ``statistic(samples, axis=-1)`` to the flattened ``[runs * tasks]`` resample. The RNG is
    ``numpy.random.default_rng(seed)``: the same input gives the same interval. One run gives a
    zero-width interval, no runs ``(nan, nan)``.

    Example:
        >>> bootstrap_ci(range(10), reps=1000, seed=0)
        (2.7, 6.4)
        >>> [round(bound, 2) for bound in bootstrap_ci(range(10), statistic=iqm, reps=1000, seed=0)]
        [2.33, 6.83]
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    runs, tasks = x.shape
    if runs == 0:
        return (math.nan, math.nan)
    rng = np.random.default_rng(seed)
    rows = rng.integers(0, runs, size=(reps, runs, tasks))
    samples = x[rows, np.arange(tasks)].reshape(reps, runs * tasks)
    values = np.asarray(statistic(samples, axis=-1), dtype=float)
    tail = (1 - confidence) / 2 * 100
    low, high = np.percentile(values, [tail, 100 - tail])
    return (float(low), float(high))


def curve_band(values, reps: int = REPS, confidence: float = 0.95, seed: int = SEED):
    """Mean over runs and its percentile-bootstrap band at every point of a common grid.

    ``values`` is ``[runs, points]`` with NaN where a run does not cover a point; each point
    uses (and resamples) only the runs that cover it. Returns ``(mean, low, high)``, each
    ``[points]`` (NaN where no run covers the point).

    Example:
        >>> mean, low, high = curve_band([[1.0, 2.0, np.nan], [3.0, 4.0, 5.0]], reps=200)
        >>> mean.tolist(), bool(low[0] <= mean[0] <= high[0]), float(low[2]), float(high[2])
        ([2.0, 3.0, 5.0], True, 5.0, 5.0)
    """
    values = np.asarray(values, dtype=float)
    runs, points = values.shape
    mean, low, high = (np.full(points, np.nan) for _ in range(3))
    covered = ~np.isnan(values)
    tail = (1 - confidence) / 2 * 100
    # points covered by the same runs share their resamples: draw resample counts per pattern
    patterns, which = np.unique(covered.T, axis=0, return_inverse=True)
    which = np.asarray(which).reshape(-1)
    for index, pattern in enumerate(patterns):
        members = np.flatnonzero(pattern)
        if members.size == 0:
            continue
        cols = np.flatnonzero(which == index)
        block = values[np.ix_(members, cols)]  # [k, cols]
        mean[cols] = block.mean(axis=0)
        rng = np.random.default_rng(seed)
        draws = rng.integers(0, members.size, size=(reps, members.size))
        counts = np.zeros((reps, members.size))
        np.add.at(counts, (np.repeat(np.arange(reps), members.size), draws.reshape(-1)), 1.0)
        resampled = counts @ block / members.size  # [reps, cols]: the mean of each resample
        low[cols], high[cols] = np.percentile(resampled, [tail, 100 - tail], axis=0)
    return mean, low, high

"""Aggregate run folders into a report: ``python -m pg_modules.app.report <run or sweep folder>... [--out DIR]``.

Finds every run under the folders given (a run folder is one that holds ``.hydra/config.yaml``;
``python train.py`` and ``python train.py -m`` sweeps write the same layout,
:mod:`pg_modules.app.run_folder`), groups the runs by their command-line overrides other than the
seed and the bookkeeping keys (:data:`IGNORED_KEYS`), aggregates each group over its seeds and
writes to ``--out`` (default: the first folder given):

- ``report.md``: one table row per group: runs (seeds), failed runs, the final evaluation reward
  (last row of ``eval/reward_mean.csv``) as the mean and as the interquartile mean (IQM), each
  with a 95% percentile-bootstrap confidence interval over runs, the frames reached and the
  training wall time; then the learning curves and the list of failed runs;
- ``report.csv``: the same table as numbers (columns :data:`CSV_COLUMNS`);
- ``curves.png``: per group the mean evaluation reward over runs with its 95% bootstrap band,
  against env frames and against training wall time (minutes).

The statistics follow rliable (:mod:`.statistics`). A run is reported as failed (counted per
group, never a crash) when its ``status.json`` says anything but ``completed`` (or is not a
status record), when the latest row of a ``sweep_summary.csv`` above it for its folder does,
when it has no evaluation rows, or when a scalar CSV it needs is unreadable (:mod:`.discovery`).

Modules: :mod:`.statistics` (IQM, bootstrap intervals), :mod:`.discovery` (runs found and read),
:mod:`.aggregation` (the table's rows, the curves' grid), :mod:`.plots` (``curves.png``),
:mod:`.cli` (the files and the command line).

Example:
    >>> iqm([1, 2, 3, 4, 100])
    3.0
    >>> group_key(["algo=a2c", "seed=3", "logger.progress_bar=False", "env=cartpole"])
    ('algo=a2c', 'env=cartpole')
"""

from pg_modules.app.report.aggregation import CSV_COLUMNS, aggregate, group_curves
from pg_modules.app.report.cli import USAGE, main, write_report
from pg_modules.app.report.discovery import IGNORED_KEYS, Run, find_runs, group_key, group_runs, load_run, load_runs
from pg_modules.app.report.plots import plot_curves
from pg_modules.app.report.statistics import bootstrap_ci, curve_band, iqm

__all__ = [
    "IGNORED_KEYS",
    "CSV_COLUMNS",
    "USAGE",
    "Run",
    "iqm",
    "bootstrap_ci",
    "curve_band",
    "group_key",
    "find_runs",
    "load_run",
    "load_runs",
    "group_runs",
    "aggregate",
    "group_curves",
    "plot_curves",
    "write_report",
    "main",
]

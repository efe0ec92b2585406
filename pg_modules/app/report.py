"""Aggregate run folders into a report: ``python -m pg_modules.app.report <run or sweep folder>... [--out DIR]``.

Finds every run under the folders given (a run folder is one that holds ``.hydra/config.yaml``;
``python train.py`` and ``python train.py -m`` sweeps write the same layout), groups the runs by
their command-line overrides other than the seed and the bookkeeping keys (:data:`IGNORED_KEYS`),
aggregates each group over its seeds and writes to ``--out`` (default: the first folder given):

- ``report.md``: one table row per group: runs (seeds), failed runs, the final evaluation reward
  (last row of ``eval/reward_mean.csv``) as the mean and as the interquartile mean (IQM), each
  with a 95% percentile-bootstrap confidence interval over runs, the frames reached and the
  training wall time; then the learning curves and the list of failed runs;
- ``report.csv``: the same table as numbers (columns :data:`CSV_COLUMNS`);
- ``curves.png``: per group the mean evaluation reward over runs with its 95% bootstrap band,
  against env frames and against training wall time (minutes).

The statistics follow rliable (Agarwal et al., 2021, "Deep RL at the edge of the statistical
precipice"): the IQM is ``scipy.stats.trim_mean(x, 0.25)`` (rliable's ``aggregate_iqm``) and
the intervals are percentile intervals of a stratified bootstrap over runs (rliable's
``StratifiedBootstrap``: runs are resampled with replacement within each task; a group here is
one task), from a fixed RNG seed, so a report is reproducible.

Run folder layout read here (written by :class:`pg_modules.app.trainers.common.RunLogger` and Hydra)::

    <run>/.hydra/config.yaml              the composed config (its ``seed``)
    <run>/.hydra/overrides.yaml           the command-line overrides, a YAML list of "key=value"
    <run>/logs/scalars/eval/reward_mean.csv   "frame,value" rows, one per evaluation
    <run>/logs/scalars/eval/wall_time.csv     training wall-time seconds at each evaluation
    <run>/logs/scalars/train/wall_time.csv    the same per training row (used when eval's is missing)
    <run>/status.json                     optional: {"status": "completed" | "failed" | "interrupted", "error": ...}
    <sweep>/sweep_summary.csv             optional: job,overrides,status,result,error,run_dir[,invocation]

A run is reported as failed (counted per group, never a crash) when its ``status.json`` says
anything but ``completed`` (or is not a status record: not JSON, not an object, an unknown
status), when the latest row of a ``sweep_summary.csv`` above it for its folder does (a sweep
run again into its folder appends rows), when it has no evaluation rows, or when a scalar CSV it
needs is unreadable (binary, NUL bytes). A job of a ``sweep_summary.csv`` whose folder is
missing and whose latest row is not ``completed`` is counted too, in the group of the summary's
``overrides``.

Example:
    >>> iqm([1, 2, 3, 4, 100])
    3.0
    >>> group_key(["algo=a2c", "seed=3", "logger.progress_bar=False", "env=cartpole"])
    ('algo=a2c', 'env=cartpole')
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats

__all__ = [
    "IGNORED_KEYS",
    "CSV_COLUMNS",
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

#: override keys that never tell groups apart: the seed (aggregated over) and bookkeeping;
#: a key matches itself and everything under it (``logger`` matches ``logger.progress_bar``)
IGNORED_KEYS = ("seed", "hydra", "resume", "logger", "device", "threads", "checkpoint")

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

#: what a ``status.json`` or a summary row may say (``pg_modules.app.sweeps.STATUSES``; not imported:
#: it would load torch); all but ``completed`` count as failed
STATUSES = ("completed", "failed", "interrupted")
SCALARS = Path("logs") / "scalars"
REPS = 2000  # bootstrap resamples (rliable's default is 50,000; 2,000 keeps a report instant)
SEED = 0
CURVE_POINTS = 500  # the most points of a learning curve's common grid


# ---------------------------------------------------------------------------------- statistics
def iqm(x, axis=None) -> float | np.ndarray:
    """Interquartile mean: the mean of the middle 50% (rliable's ``aggregate_iqm``,
    ``scipy.stats.trim_mean(x, 0.25)``), over all values or along ``axis``.

    >>> iqm([1, 2, 3, 4, 100])
    3.0
    """
    result = stats.trim_mean(np.asarray(x, dtype=float), 0.25, axis=axis)
    return float(result) if np.ndim(result) == 0 else result


def _mean(x, axis=None):
    return np.mean(x, axis=axis)


def bootstrap_ci(x, statistic=_mean, reps: int = REPS, confidence: float = 0.95, seed: int = SEED) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of ``statistic`` over runs, as rliable's
    ``get_interval_estimates`` (``method="percentile"``).

    ``x`` is ``[runs]`` or ``[runs, tasks]``; the bootstrap is stratified like rliable's: each
    resample draws ``runs`` runs with replacement within every task (column) and applies
    ``statistic(samples, axis=-1)`` to the flattened ``[runs * tasks]`` resample. The RNG is
    ``numpy.random.default_rng(seed)``: the same input gives the same interval. One run gives a
    zero-width interval, no runs ``(nan, nan)``.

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


# -------------------------------------------------------------------------------------- runs
def _key(override: str) -> str:
    return override.lstrip("+~").split("=", 1)[0].split("@", 1)[0].strip()


def group_key(overrides) -> tuple[str, ...]:
    """The overrides that define a run's group: all but the seed and the bookkeeping keys
    (:data:`IGNORED_KEYS`), sorted, so that the command line's order does not matter.

    >>> group_key(["seed=1", "env=cartpole", "algo=ppo", "hydra.sweep.dir=x", "threads=2"])
    ('algo=ppo', 'env=cartpole')
    """
    kept = []
    for override in overrides:
        key = str(override).strip()
        name = _key(key)
        if any(name == ignored or name.startswith(ignored + ".") for ignored in IGNORED_KEYS):
            continue
        kept.append(key)
    return tuple(sorted(kept))


def _label(key: tuple[str, ...]) -> str:
    return " ".join(key) if key else "default"


@dataclass
class Run:
    """One run folder, read: ``frames``/``rewards`` are its evaluations (``eval/reward_mean``),
    ``wall_times`` the training wall-time seconds at each (None when the run logged none)."""

    path: Path
    overrides: list[str] = field(default_factory=list)
    seed: int | None = None
    frames: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rewards: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wall_times: np.ndarray | None = None
    failed: bool = False
    reason: str = ""

    @property
    def key(self) -> tuple[str, ...]:
        return group_key(self.overrides)

    @property
    def label(self) -> str:
        return _label(self.key)

    @property
    def final_reward(self) -> float:
        return float(self.rewards[-1]) if len(self.rewards) else math.nan

    @property
    def final_frames(self) -> float:
        return float(self.frames[-1]) if len(self.frames) else math.nan

    @property
    def final_wall_time(self) -> float:
        return float(self.wall_times[-1]) if self.wall_times is not None and len(self.wall_times) else math.nan


def _natural(path: Path):
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", str(path))]


def find_runs(*folders) -> list[Path]:
    """Every run folder (one holding ``.hydra/config.yaml``) at or under ``folders``, in
    natural order (``2_...`` before ``10_...``), each once; nothing under a run is searched.

    >>> import tempfile
    >>> root = Path(tempfile.mkdtemp())
    >>> for name in ("10_seed=1", "2_seed=0"):
    ...     _ = (root / name / ".hydra").mkdir(parents=True), (root / name / ".hydra" / "config.yaml").write_text("seed: 0")
    >>> [run.name for run in find_runs(root)]
    ['2_seed=0', '10_seed=1']
    """
    found: dict[Path, None] = {}
    visited: set[str] = set()
    for folder in folders:
        for dirpath, dirnames, _ in os.walk(folder, followlinks=True):
            here = Path(dirpath)
            real = os.path.realpath(dirpath)
            if real in visited:  # a symlink loop, or a folder given twice
                dirnames[:] = []
                continue
            visited.add(real)
            if (here / ".hydra" / "config.yaml").is_file():
                found.setdefault(here.resolve(), None)
                dirnames[:] = []  # a run's own folders hold no runs
                continue
            dirnames[:] = [name for name in dirnames if name != ".hydra"]
    return sorted(found, key=_natural)


class Unreadable(ValueError):
    """A run's file that cannot be read as what it should be; the message is the run's reason."""


def _read_csv(path: Path, name: str = "") -> np.ndarray | None:
    """``[rows, (frame, value)]`` of a scalar CSV (a header row, if any, skipped), None when absent
    or empty; :class:`Unreadable` (``"<name> unreadable (...)"``) when it is not a text CSV."""
    if not path.is_file() or path.stat().st_size == 0:
        return None
    name = name or str(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise Unreadable(f"{name} unreadable ({error.strerror or error})") from None
    if b"\0" in data:
        raise Unreadable(f"{name} unreadable (NUL bytes: not a text CSV)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise Unreadable(f"{name} unreadable (binary: not UTF-8 text)") from None
    rows = []
    try:
        for row in csv.reader(io.StringIO(text, newline="")):
            try:
                rows.append((float(row[0]), float(row[1])))
            except (ValueError, IndexError):
                continue  # a header or a half-written last line
    except csv.Error as error:
        raise Unreadable(f"{name} unreadable (not a CSV: {error})") from None
    return np.asarray(rows, dtype=float).reshape(-1, 2) if rows else None


def _yaml(path: Path):
    import yaml

    try:
        return yaml.safe_load(path.read_text())
    except (OSError, ValueError, yaml.YAMLError):  # UnicodeDecodeError (binary) is a ValueError
        return None


def load_run(path, status: dict | None = None) -> Run:
    """Read one run folder: its overrides, seed, evaluations and wall times, and whether it
    failed. ``status`` is its row of a ``sweep_summary.csv``, if any.

    >>> run = load_run(Path("no/such/run"))
    >>> run.failed, run.reason, run.label
    (True, 'no eval rows', 'default')
    """
    path = Path(path)
    # a run resumed in its folder keeps its first invocation's overrides as overrides.1.yaml
    # (the later ones only continue it: a budget, a learning rate)
    first = path / ".hydra" / "overrides.1.yaml"
    overrides = _yaml(first if first.is_file() else path / ".hydra" / "overrides.yaml")
    overrides = [str(item) for item in overrides] if isinstance(overrides, list) else []
    config = _yaml(path / ".hydra" / "config.yaml")
    seed = config.get("seed") if isinstance(config, dict) else None
    run = Run(path=path, overrides=overrides, seed=seed)

    reasons = []
    state = path / "status.json"
    if state.exists():
        reasons += _status_file(state)
    if status is not None:
        reasons += _status_problem(status, "sweep_summary.csv")
    try:
        rewards = _read_csv(path / SCALARS / "eval" / "reward_mean.csv", "logs/scalars/eval/reward_mean.csv")
        if rewards is not None:
            run.frames, run.rewards = rewards[:, 0], rewards[:, 1]
            clock = _read_csv(path / SCALARS / "eval" / "wall_time.csv", "logs/scalars/eval/wall_time.csv")
            if clock is None:
                clock = _read_csv(path / SCALARS / "train" / "wall_time.csv", "logs/scalars/train/wall_time.csv")
            if clock is not None:  # the wall time at each evaluation's frame count
                order = np.argsort(clock[:, 0], kind="stable")
                run.wall_times = np.interp(run.frames, clock[order, 0], clock[order, 1])
        else:
            reasons.append("no eval rows")
    except Unreadable as error:
        reasons.append(str(error))
    run.failed, run.reason = bool(reasons), "; ".join(reasons)
    return run


def _status_problem(record, where: str) -> list[str]:
    """Why a ``status.json``'s record or a summary row says the run did not complete: ``[]`` when
    it says ``completed``.

    >>> _status_problem({"status": "interrupted", "error": "SIGINT"}, "status.json")
    ['status.json: interrupted (SIGINT)']
    >>> _status_problem([1], "status.json"), _status_problem({"status": "ok"}, "status.json")
    (['status.json unreadable (not a status record: a JSON list)'], ["status.json: unknown status 'ok'"])
    """
    if not isinstance(record, dict):
        return [f"{where} unreadable (not a status record: a JSON {_JSON_TYPES.get(type(record), type(record).__name__)})"]
    status = record.get("status")
    if status == "completed":
        return []
    if status not in STATUSES:
        return [f"{where}: unknown status {status!r}" if status else f"{where}: no status"]
    error = record.get("error")
    return [f"{where}: {status}" + (f" ({error})" if error else "")]


_JSON_TYPES = {list: "list", str: "string", int: "number", float: "number", bool: "boolean", type(None): "null"}


def _status_file(path: Path) -> list[str]:
    """:func:`_status_problem` of a ``status.json``, or why it cannot be read."""
    try:
        record = json.loads(path.read_bytes())
    except OSError as error:
        return [f"{path.name} unreadable ({error.strerror or error})"]
    except ValueError:  # not UTF-8 (binary), not JSON
        return [f"{path.name} unreadable (not JSON)"]
    return _status_problem(record, path.name)


def _summary_rows(folders) -> list[tuple[Path, dict, bool]]:
    """``(sweep folder, row, inside)`` of every ``sweep_summary.csv`` at, under or directly
    above the folders (``inside``: at or under one, so its jobs belong to the report)."""
    rows = []
    candidates = []
    for folder in folders:
        folder = Path(folder).resolve()
        candidates.append((folder.parent / "sweep_summary.csv", False))  # the sweep of a run folder given
        for dirpath, dirnames, filenames in os.walk(folder, followlinks=True):
            if "sweep_summary.csv" in filenames:
                candidates.append((Path(dirpath) / "sweep_summary.csv", True))
            if (Path(dirpath) / ".hydra" / "config.yaml").is_file():
                dirnames[:] = []
    inside_of: dict[Path, bool] = {}
    for summary, inside in candidates:
        inside_of[summary] = inside_of.get(summary, False) or inside
    for summary, inside in inside_of.items():
        if not summary.is_file():
            continue
        try:
            with open(summary, newline="", errors="replace") as file:
                rows += [(summary.parent, row, inside) for row in csv.DictReader(file)]
        except (OSError, ValueError, csv.Error):
            continue
    return rows


def _summary_path(sweep: Path, row: dict, runs: list[Path]) -> Path | None:
    """The run folder a ``sweep_summary.csv`` row names: by ``run_dir``, else by job number."""
    run_dir = (row.get("run_dir") or "").strip()
    if run_dir:
        for base in (Path.cwd(), sweep):
            candidate = (base / run_dir).resolve()
            if candidate in runs:
                return candidate
        by_name = [run for run in runs if run.parent == sweep and run.name == Path(run_dir).name]
        if by_name:
            return by_name[0]
    job = (row.get("job") or "").strip()
    if job:
        by_job = [run for run in runs if run.parent == sweep and (run.name == job or run.name.startswith(job + "_"))]
        if by_job:
            return by_job[0]
    return None


def _parse_overrides(text: str) -> list[str]:
    text = (text or "").strip()
    if text.startswith("["):
        parsed = _yaml_text(text)
        if isinstance(parsed, list):
            return [str(item) for item in parsed]
    return text.split()


def _yaml_text(text: str):
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return None


def load_runs(*folders) -> list[Run]:
    """:func:`load_run` of every run :func:`find_runs` finds, with the status that a
    ``sweep_summary.csv`` gives it (the one of a run's own sweep too; a job's latest row, as a
    sweep run again into its folder appends), plus one failed :class:`Run` for each job whose
    folder is missing and whose latest row is not ``completed``, of a summary at or under ``folders``."""
    paths = find_runs(*folders)
    statuses: dict[Path, dict] = {}
    gone: dict[tuple[Path, str], tuple[dict, bool]] = {}
    for sweep, row, inside in _summary_rows(folders):  # in the order written: the last row of a job wins
        path = _summary_path(sweep, row, paths)
        if path is not None:
            statuses[path] = row
        else:
            run_dir = (row.get("run_dir") or "").strip()
            name = os.path.normpath(run_dir) if run_dir else f"job {row.get('job') or '?'}"
            gone[(sweep, name)] = (row, inside)
    missing = []
    for (sweep, name), (row, inside) in gone.items():
        problems = _status_problem(row, "sweep_summary.csv")
        if inside and problems:
            missing.append(
                Run(
                    path=sweep / name,
                    overrides=_parse_overrides(row.get("overrides") or ""),
                    failed=True,
                    reason=f"{problems[0]}; no run folder",
                )
            )
    return [load_run(path, statuses.get(path)) for path in paths] + missing


def group_runs(runs) -> dict[tuple[str, ...], list[Run]]:
    """Runs by :func:`group_key`, groups in the order of their first run.

    >>> runs = [Run(Path("a"), ["algo=a2c", "seed=0"]), Run(Path("b"), ["algo=ppo"]), Run(Path("c"), ["seed=1", "algo=a2c"])]
    >>> {key: [run.path.name for run in group] for key, group in group_runs(runs).items()}
    {('algo=a2c',): ['a', 'c'], ('algo=ppo',): ['b']}
    """
    groups: dict[tuple[str, ...], list[Run]] = {}
    for run in runs:
        groups.setdefault(run.key, []).append(run)
    return groups


def _short_labels(keys) -> tuple[dict[tuple, str], tuple[str, ...]]:
    """Each group's overrides that not every group shares, and the shared ones."""
    keys = list(keys)
    shared = tuple(sorted(set.intersection(*(set(key) for key in keys)))) if len(keys) > 1 else ()
    return {key: _label(tuple(item for item in key if item not in shared)) for key in keys}, shared


# -------------------------------------------------------------------------------- aggregation
def aggregate(runs, reps: int = REPS, seed: int = SEED) -> list[dict]:
    """One row per group (the columns of :data:`CSV_COLUMNS`): runs and failed runs, seeds,
    the final evaluation reward's mean and IQM over the group's successful runs with their 95%
    bootstrap intervals (each group from ``seed``), frames reached and wall time (means).

    >>> runs = [Run(Path(f"r{i}"), ["algo=a2c", f"seed={i}"], seed=i, frames=np.array([1000.0]),
    ...             rewards=np.array([float(r)]), wall_times=np.array([60.0])) for i, r in enumerate([10, 20, 30])]
    >>> row = aggregate(runs + [Run(Path("bad"), ["algo=a2c"], failed=True, reason="no eval rows")])[0]
    >>> row["group"], row["runs"], row["failed"], row["seeds"], row["reward_mean"], row["reward_iqm"], row["wall_time_min_mean"]
    ('algo=a2c', 3, 1, '0;1;2', 20.0, 20.0, 1.0)
    """
    groups = group_runs(runs)
    labels, _ = _short_labels(groups)
    rows = []
    for key, members in groups.items():
        good = [run for run in members if not run.failed]
        finals = np.array([run.final_reward for run in good])
        walls = np.array([run.final_wall_time for run in good])
        walls = walls[~np.isnan(walls)]
        nan = math.nan
        rows.append(
            {
                "group": _label(key),
                "label": labels[key],
                "runs": len(good),
                "failed": len(members) - len(good),
                "seeds": ";".join(str(run.seed) for run in good),
                "reward_mean": float(finals.mean()) if len(good) else nan,
                **dict(
                    zip(("reward_mean_ci_low", "reward_mean_ci_high"), bootstrap_ci(finals, _mean, reps, seed=seed), strict=True)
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


def group_curves(runs, axis: str = "frames", reps: int = REPS, seed: int = SEED) -> dict[tuple[str, ...], dict]:
    """Per group, the evaluation reward on a common grid: ``{"x", "mean", "low", "high", "runs"}``.

    ``axis`` is ``"frames"`` (env frames) or ``"wall_time"`` (training minutes). Each successful
    run is interpolated onto the union of the group's x values, within its own range only;
    :func:`curve_band` gives the mean and the 95% bootstrap band over the runs covering a point.
    Runs without wall times are left out of ``"wall_time"``; a group with no run is left out.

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


def plot_curves(runs, path=None, reps: int = REPS, seed: int = SEED, title: str = ""):
    """Two panels, the evaluation reward against env frames and against training wall time
    (minutes): per group a mean line (labelled with the group's distinguishing overrides) and
    its 95% bootstrap band. Saves to ``path`` when given; returns the matplotlib Figure (its
    axes' lines are the group means, in group order).

    >>> fig = plot_curves([Run(Path("a"), frames=np.array([0.0, 1.0]), rewards=np.array([1.0, 2.0]))], reps=10)
    >>> [len(ax.get_lines()) for ax in fig.axes], fig.axes[0].get_lines()[0].get_ydata().tolist()
    ([1, 0], [1.0, 2.0])
    """
    import matplotlib
    from matplotlib.figure import Figure  # no pyplot: no global figure, the caller's backend untouched

    labels, _ = _short_labels(group_runs(runs))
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


# ------------------------------------------------------------------------------------ output
def _fmt(value: float, digits: int = 1) -> str:
    return "—" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:,.{digits}f}"


def _interval(center: float, low: float, high: float) -> str:
    return "—" if math.isnan(center) else f"{_fmt(center)} [{_fmt(low)}, {_fmt(high)}]"


def _markdown(rows: list[dict], runs: list[Run], folders, out: Path, reps: int, seed: int, shared) -> str:
    failed = [run for run in runs if run.failed]
    where = ", ".join(f"`{folder}`" for folder in folders)
    lines = [
        "# Run report",
        "",
        f"{len(runs)} runs ({len(failed)} failed) in {len(rows)} groups, from {where}. Final evaluation "
        f"reward (the last evaluation of each run): mean and interquartile mean (IQM) over the runs "
        f"(seeds) of a group, each with a 95% percentile-bootstrap confidence interval "
        f"({reps} resamples over runs, seed {seed}). Frames and wall time: means over the runs.",
        "",
    ]
    if shared:
        lines += [f"Overrides shared by every group: `{' '.join(shared)}`", ""]
    lines += [
        "| group | runs (completed) | failed | final eval reward: mean [95% CI] | IQM [95% CI] | frames | wall time (min) |",
        "|---|---:|---:|---|---|---:|---:|",
    ]
    for row in rows:
        lines.append(
            f"| {row['label'].replace('|', chr(92) + '|')} | {row['runs']} | {row['failed']} "
            f"| {_interval(row['reward_mean'], row['reward_mean_ci_low'], row['reward_mean_ci_high'])} "
            f"| {_interval(row['reward_iqm'], row['reward_iqm_ci_low'], row['reward_iqm_ci_high'])} "
            f"| {_fmt(row['frames_mean'], 0)} | {_fmt(row['wall_time_min_mean'], 2)} |"
        )
    lines += ["", "![learning curves: eval reward against env frames and wall time](curves.png)", ""]
    if failed:
        lines += ["## Failed runs", ""]
        for run in failed:
            try:
                shown = os.path.relpath(run.path, out)
            except ValueError:
                shown = str(run.path)
            lines.append(f"- `{shown}` ({run.label}): {run.reason}")
        lines.append("")
    return "\n".join(lines)


def write_report(*folders, out=None, reps: int = REPS, seed: int = SEED) -> dict[str, Path]:
    """Find, group and aggregate the runs under ``folders`` and write ``report.md``,
    ``report.csv`` and ``curves.png`` to ``out`` (default: the first folder). Returns their
    paths by name (``"md"``, ``"csv"``, ``"png"``). Raises FileNotFoundError for a missing
    folder and LookupError when no run is found.

    >>> import tempfile
    >>> write_report(tempfile.mkdtemp())  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    LookupError: no runs found under ...
    """
    if not folders:
        raise ValueError("give at least one run or sweep folder")
    for folder in folders:
        if not str(folder).strip() or not Path(folder).exists():
            raise FileNotFoundError(f"no such folder: {folder}")
        if not Path(folder).is_dir():
            raise NotADirectoryError(f"not a folder: {folder} (give a run or sweep folder)")
    runs = load_runs(*folders)
    if not runs:
        raise LookupError(f"no runs found under {', '.join(str(folder) for folder in folders)} (no .hydra/config.yaml)")
    out = Path(out if out is not None else folders[0])
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"--out {out}: not a folder")
    out.mkdir(parents=True, exist_ok=True)
    rows = aggregate(runs, reps=reps, seed=seed)
    _, shared = _short_labels(group_runs(runs))
    paths = {"md": out / "report.md", "csv": out / "report.csv", "png": out / "curves.png"}
    with open(paths["csv"], "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=CSV_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    paths["md"].write_text(_markdown(rows, runs, folders, out, reps, seed, shared))
    plot_curves(runs, paths["png"], reps=reps, seed=seed)
    return paths


USAGE = "report: give one or more run or sweep folders, e.g. python -m pg_modules.app.report multirun/2026-12-21/10-00-00"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``report: <what>``, exit 2 (``--help`` stays argparse's own)."""

    def error(self, message: str):
        if "required: folders" in message:
            line = USAGE
        else:
            line = f"report: {message} (python -m pg_modules.app.report --help)"
        print(line, file=sys.stderr)
        raise SystemExit(2)


def _count(least: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < least:
            raise argparse.ArgumentTypeError(f"{value}: must be at least {least}")
        return value

    return parse


def main(argv=None) -> int:
    """The command line; returns the exit status (2 with one ``report: ...`` line on stderr for
    no folder or a bad argument, a missing folder, no runs, or a report that cannot be written)."""
    parser = _Parser(
        prog="python -m pg_modules.app.report",
        description="Aggregate run or sweep folders over seeds: report.md, report.csv and curves.png.",
    )
    parser.add_argument("folders", nargs="+", help="run folders, sweep folders (multirun/<date>/<time>) or any folder above them")
    parser.add_argument("--out", default=None, help="where to write the report (default: the first folder)")
    parser.add_argument("--reps", type=_count(1), default=REPS, help=f"bootstrap resamples (default {REPS})")
    parser.add_argument("--seed", type=_count(0), default=SEED, help=f"bootstrap RNG seed (default {SEED})")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_info:  # --help (0) or one line printed (2)
        return exit_info.code if isinstance(exit_info.code, int) else 2
    try:
        paths = write_report(*args.folders, out=args.out, reps=args.reps, seed=args.seed)
    except (OSError, LookupError) as error:  # FileNotFoundError, NotADirectoryError, a report that cannot be written
        print(f"report: {error}", file=sys.stderr)
        return 2
    print(f"report: {paths['md']}, {paths['csv']}, {paths['png']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

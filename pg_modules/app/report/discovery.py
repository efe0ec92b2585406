"""Finding the runs of a report and reading them: run folders, their overrides and seeds, their
evaluations, and whether they failed (``status.json``, a sweep's ``sweep_summary.csv``).

Example:
    >>> group_key(["algo=a2c", "seed=3", "logger.progress_bar=False", "env=cartpole"])
    ('algo=a2c', 'env=cartpole')
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pg_modules.app.run_folder import (
    HYDRA_FOLDER,
    STATUS_FILE,
    STATUSES,
    SUMMARY_FILE,
    UnreadableFile,
    hydra_file,
    is_run_folder,
    read_scalar_csv,
    scalar_path,
)

__all__ = [
    "IGNORED_KEYS",
    "Run",
    "group_key",
    "group_label",
    "find_runs",
    "load_run",
    "load_runs",
    "group_runs",
    "short_labels",
]

#: override keys that never tell groups apart: the seed (aggregated over) and bookkeeping;
#: a key matches itself and everything under it (``logger`` matches ``logger.progress_bar``)
IGNORED_KEYS = ("seed", "hydra", "resume", "logger", "device", "threads", "checkpoint")


def _key(override: str) -> str:
    return override.lstrip("+~").split("=", 1)[0].split("@", 1)[0].strip()


def group_key(overrides) -> tuple[str, ...]:
    """The overrides that define a run's group: all but the seed and the bookkeeping keys
    (:data:`IGNORED_KEYS`), sorted, so that the command line's order does not matter.

    Example:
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


def group_label(key: tuple[str, ...]) -> str:
    """Returns a group's label: its overrides, or ``"default"`` for none.

    Example:
        >>> group_label(("algo=ppo", "env=cartpole")), group_label(())
        ('algo=ppo env=cartpole', 'default')
    """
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
        return group_label(self.key)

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

    Example:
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
            if is_run_folder(here):
                found.setdefault(here.resolve(), None)
                dirnames[:] = []  # a run's own folders hold no runs
                continue
            dirnames[:] = [name for name in dirnames if name != HYDRA_FOLDER]
    return sorted(found, key=_natural)


def _read_scalar(run_dir: Path, name: str):
    """:func:`~pg_modules.app.run_folder.read_scalar_csv` of the scalar ``name``, named in errors by
    its path in the run folder (``logs/scalars/eval/reward_mean.csv``)."""
    path = scalar_path(run_dir, name)
    return read_scalar_csv(path, path.relative_to(run_dir).as_posix())


def _yaml(path: Path):
    import yaml

    try:
        return yaml.safe_load(path.read_text())
    except (OSError, ValueError, yaml.YAMLError):  # UnicodeDecodeError (binary) is a ValueError
        return None


def load_run(path, status: dict | None = None) -> Run:
    """Read one run folder: its overrides, seed, evaluations and wall times, and whether it
    failed. ``status`` is its row of a ``sweep_summary.csv``, if any.

    Example:
        >>> run = load_run(Path("no/such/run"))
        >>> run.failed, run.reason, run.label
        (True, 'no eval rows', 'default')
    """
    path = Path(path)
    # a run resumed in its folder keeps its first invocation's overrides as overrides.1.yaml
    # (the later ones only continue it: a budget, a learning rate)
    first = hydra_file(path, "overrides.1")
    overrides = _yaml(first if first.is_file() else hydra_file(path, "overrides"))
    overrides = [str(item) for item in overrides] if isinstance(overrides, list) else []
    config = _yaml(hydra_file(path, "config"))
    seed = config.get("seed") if isinstance(config, dict) else None
    run = Run(path=path, overrides=overrides, seed=seed)

    reasons = []
    state = path / STATUS_FILE
    if state.exists():
        reasons += _status_file(state)
    if status is not None:
        reasons += _status_problem(status, SUMMARY_FILE)
    try:
        rewards = _read_scalar(path, "eval/reward_mean")
        if rewards is not None:
            run.frames, run.rewards = rewards[:, 0], rewards[:, 1]
            clock = _read_scalar(path, "eval/wall_time")
            if clock is None:
                clock = _read_scalar(path, "train/wall_time")
            if clock is not None:  # the wall time at each evaluation's frame count
                order = np.argsort(clock[:, 0], kind="stable")
                run.wall_times = np.interp(run.frames, clock[order, 0], clock[order, 1])
        else:
            reasons.append("no eval rows")
    except UnreadableFile as error:
        reasons.append(str(error))
    run.failed, run.reason = bool(reasons), "; ".join(reasons)
    return run


def _status_problem(record, where: str) -> list[str]:
    """Why a ``status.json``'s record or a summary row says the run did not complete: ``[]`` when
    it says ``completed``.

    Example:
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
        candidates.append((folder.parent / SUMMARY_FILE, False))  # the sweep of a run folder given
        for dirpath, dirnames, filenames in os.walk(folder, followlinks=True):
            if SUMMARY_FILE in filenames:
                candidates.append((Path(dirpath) / SUMMARY_FILE, True))
            if is_run_folder(dirpath):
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
        problems = _status_problem(row, SUMMARY_FILE)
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

    Example:
        >>> runs = [Run(Path("a"), ["algo=a2c", "seed=0"]), Run(Path("b"), ["algo=ppo"]), Run(Path("c"), ["seed=1", "algo=a2c"])]
        >>> {key: [run.path.name for run in group] for key, group in group_runs(runs).items()}
        {('algo=a2c',): ['a', 'c'], ('algo=ppo',): ['b']}
    """
    groups: dict[tuple[str, ...], list[Run]] = {}
    for run in runs:
        groups.setdefault(run.key, []).append(run)
    return groups


def short_labels(keys) -> tuple[dict[tuple, str], tuple[str, ...]]:
    """Each group's overrides that not every group shares, and the shared ones."""
    keys = list(keys)
    shared = tuple(sorted(set.intersection(*(set(key) for key in keys)))) if len(keys) > 1 else ()
    return {key: group_label(tuple(item for item in key if item not in shared)) for key in keys}, shared

"""The report's command line and files: ``python -m pg_modules.app.report <run or sweep folder>... [--out DIR]``
writes ``report.md``, ``report.csv`` and ``curves.png``.

Example:
    >>> main(["--reps", "0", "runs"])
    2
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
from pathlib import Path

from pg_modules.app.report.aggregation import CSV_COLUMNS, aggregate
from pg_modules.app.report.discovery import Run, group_runs, load_runs, short_labels
from pg_modules.app.report.plots import plot_curves
from pg_modules.app.report.statistics import REPS, SEED

__all__ = ["USAGE", "write_report", "main"]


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
    """Finds, groups and aggregates the runs under ``folders`` and writes ``report.md``, ``report.csv`` and ``curves.png``.

    Args:
        folders: run folders, sweep folders or any folder above them.
        out: where to write (default: the first folder).
        reps: bootstrap resamples.
        seed: the bootstrap's RNG seed.

    Returns:
        The files' paths by name (``"md"``, ``"csv"``, ``"png"``). FileNotFoundError for a missing
        folder, LookupError when no run is found.

    Example:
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
    _, shared = short_labels(group_runs(runs))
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
    """Runs the command line.

    Args:
        argv: the arguments (default: ``sys.argv[1:]``).

    Returns:
        The exit status: 0, or 2 with one ``report: ...`` line on stderr for no folder or a bad
        argument, a missing folder, no runs, or a report that cannot be written.
    """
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

"""Benchmarks: each script prints its figures beside the machine line; what they share is here."""

from __future__ import annotations

from pathlib import Path

#: overrides that keep evaluation and checkpoints out of a timed run's way
QUIET = [
    "eval.interval_frames=0",
    "eval.episodes=1",
    "eval.max_steps=1",
    "eval.stop_when_solved=false",
    "checkpoint.interval_frames=0",
    "logger.progress_bar=false",
]


def _machine_log_line(run_dir: Path) -> str | None:
    log = (Path(run_dir) / "train.log").read_text()
    return next((line for line in log.splitlines() if " - machine: " in line and "precision=" in line), None)


def logged_precision(run_dir: Path) -> str:
    """How a ``train.py`` run chose its precision, from the machine line of its ``train.log``
    (``precision=auto: bfloat16 (...)``, ``precision=float32``, ...)."""
    line = _machine_log_line(run_dir)
    return line[line.index("precision=") :] if line else "precision not logged"


def logged_threads(run_dir: Path) -> tuple[int, str]:
    """The torch threads a ``train.py`` run trained with and how it chose them (``threads=auto: 1
    (...)``, ``threads=2``), from the machine line of its ``train.log``."""
    line = _machine_log_line(run_dir)
    if line is None or "torch threads: " not in line or "threads=" not in line:
        raise ValueError(f"{run_dir}/train.log: no machine line with the torch threads")
    count = int(line.split("torch threads: ", 1)[1].split(";", 1)[0].split(",", 1)[0])
    choice = line[line.index("; threads=") + 2 :].split("; precision=", 1)[0]
    return count, choice

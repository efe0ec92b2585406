"""Benchmarks: each script prints its figures beside the machine line; what they share is here."""

from __future__ import annotations

from pathlib import Path


def logged_precision(run_dir: Path) -> str:
    """How a ``train.py`` run chose its precision, from the machine line of its ``train.log``
    (``precision=auto: bfloat16 (...)``, ``precision=float32``, ...)."""
    log = (Path(run_dir) / "train.log").read_text()
    line = next((line for line in log.splitlines() if " - machine: " in line and "precision=" in line), None)
    return line[line.index("precision=") :] if line else "precision not logged"

"""What stops a run: a diverged update, a signal, a resume that cannot go on.

Example:
    >>> error = TrainingInterrupted(2, frames=300, run_dir="outputs/run")
    >>> error.exit_code, str(error)
    (130, 'SIGINT: interrupted at frame 300: checkpoint saved in outputs/run; resume=outputs/run continues')
"""

from __future__ import annotations

import signal
from pathlib import Path

from pg_modules.app.run_folder import resume_override

__all__ = ["TrainingDiverged", "TrainingInterrupted", "ResumeError"]


class TrainingDiverged(RuntimeError):
    """A loss, gradient or parameter came out NaN or infinite, or the parameters diverged; nothing
    of that step is saved and the last checkpoint is kept."""


class TrainingInterrupted(RuntimeError):
    """SIGINT or SIGTERM stopped training at the end of a batch, after a checkpoint was written.

    Args:
        signum: the signal's number.
        frames: the env frames trained when it stopped.
        run_dir: the run folder that holds the checkpoint.

    ``exit_code`` is 128 + ``signum`` (130 for SIGINT, 143 for SIGTERM), the shell's convention
    for a process ended by a signal.
    """

    def __init__(self, signum: int, frames: int, run_dir: str | Path):
        self.signum, self.frames, self.run_dir = signum, frames, Path(run_dir)
        self.exit_code = 128 + signum
        super().__init__(
            f"{signal.Signals(signum).name}: interrupted at frame {frames}: checkpoint saved in {self.run_dir}; "
            f"{resume_override(self.run_dir)} continues"
        )


class ResumeError(ValueError):
    """``resume=`` names a checkpoint that this run's config cannot continue."""

"""Trainers: the on-policy loop, and what every trainer shares (:mod:`.common`).

Example:
    >>> from pg_modules.trainers import OnPolicyTrainer
"""

from pg_modules.trainers.common import NonFiniteLossError, ResumeError, evaluate, plot_run
from pg_modules.trainers.on_policy import OnPolicyTrainer

__all__ = ["OnPolicyTrainer", "NonFiniteLossError", "ResumeError", "evaluate", "plot_run"]

"""Trainers: the shared skeleton (:mod:`.base`), the on-policy loop, the off-policy (replay-buffer)
loop, and what every trainer uses: :mod:`.errors`, :mod:`.optim`, :mod:`.evaluation`,
:mod:`.run_logger`, :mod:`.checkpoint`, :mod:`.resume`, :mod:`.rng`, :mod:`.device`.

Example:
    >>> from pg_modules.app.trainers import OffPolicyTrainer, OnPolicyTrainer, trainer_class
    >>> trainer_class("ddpg") is OffPolicyTrainer, trainer_class("ppo") is OnPolicyTrainer
    (True, True)
"""

from pg_modules.app.algorithms import algorithm
from pg_modules.app.plots import plot_run
from pg_modules.app.trainers.base import Trainer
from pg_modules.app.trainers.checkpoint import load_checkpoint, save_checkpoint
from pg_modules.app.trainers.errors import ResumeError, TrainingDiverged
from pg_modules.app.trainers.evaluation import evaluate
from pg_modules.app.trainers.off_policy import OffPolicyTrainer
from pg_modules.app.trainers.on_policy import OnPolicyTrainer, make_collector
from pg_modules.app.trainers.optim import make_optimizer
from pg_modules.app.trainers.replay_buffer import make_replay_buffer
from pg_modules.app.trainers.run_logger import RunLogger

__all__ = [
    "Trainer",
    "OnPolicyTrainer",
    "OffPolicyTrainer",
    "trainer_class",
    "make_collector",
    "make_replay_buffer",
    "make_optimizer",
    "evaluate",
    "RunLogger",
    "plot_run",
    "save_checkpoint",
    "load_checkpoint",
    "TrainingDiverged",
    "ResumeError",
]


def trainer_class(algo: str) -> type[Trainer]:
    """The trainer of ``algo=`` (an ``algo.name``): off-policy for an :attr:`~pg_modules.app.algorithms.base.Algorithm.off_policy` one."""
    return OffPolicyTrainer if algorithm(algo).off_policy else OnPolicyTrainer

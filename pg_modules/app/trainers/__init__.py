"""Trainers: the shared skeleton (:mod:`.base`), the on-policy loop, the off-policy (replay-buffer)
loop, and the helpers every trainer uses (:mod:`.common`).

Example:
    >>> from pg_modules.app.trainers import OffPolicyTrainer, OnPolicyTrainer, trainer_class
    >>> trainer_class("ddpg") is OffPolicyTrainer, trainer_class("ppo") is OnPolicyTrainer
    (True, True)
"""

from pg_modules.app.algorithms.factory import OFF_POLICY_ALGOS
from pg_modules.app.trainers.base import Trainer
from pg_modules.app.trainers.common import (
    NonFiniteLossError,
    ResumeError,
    RunLogger,
    evaluate,
    load_checkpoint,
    make_optimizer,
    plot_run,
    save_checkpoint,
)
from pg_modules.app.trainers.off_policy import OffPolicyTrainer, make_replay_buffer
from pg_modules.app.trainers.on_policy import OnPolicyTrainer, make_collector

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
    "NonFiniteLossError",
    "ResumeError",
]


def trainer_class(algo: str) -> type[Trainer]:
    """The trainer of ``algo=`` (an ``algo.name``): off-policy for :data:`~pg_modules.app.algorithms.factory.OFF_POLICY_ALGOS`."""
    return OffPolicyTrainer if algo in OFF_POLICY_ALGOS else OnPolicyTrainer

"""The schema of the ``diagnostics`` block (``conf/diagnostics.yaml``), in the schema language of
:mod:`pg_modules.app.config.fields`; :func:`pg_modules.app.config.validation.validate` checks it
on top of the run config (``validate(cfg, extra=(DIAGNOSTICS,))``).

Example:
    >>> from omegaconf import OmegaConf
    >>> from pg_modules.app.config import ConfigError
    >>> try:
    ...     Int("batches", 2).check(OmegaConf.create({"diagnostics": {"batches": 0}}), "diagnostics")
    ... except ConfigError as error:
    ...     print(error)
    diagnostics.batches = 0: must be an integer >= 2
"""

from __future__ import annotations

from pathlib import Path

from pg_modules.app.algorithms import algorithm
from pg_modules.app.config.fields import Bool, Choice, ConfigError, Int, Real, RealList, Schema, Str, fail
from pg_modules.app.run_folder import CHECKPOINT_NAME

__all__ = ["CRITIC_SOURCES", "DIAGNOSTICS", "checkpoint_file"]

#: ``diagnostics.critic``: the V(s) of the critic-based choices, fitted per snapshot or the checkpoint's own
CRITIC_SOURCES = ("fit", "checkpoint")


def checkpoint_file(checkpoint) -> Path:
    """The checkpoint file of ``diagnostics.checkpoint``.

    Unlike ``resume=``'s lookup it never searches around a missing path (whose parent may be ``/``).

    Args:
        checkpoint: a ``checkpoint.pt`` or a train.py run folder holding one.

    Returns:
        The file's path; :class:`~pg_modules.app.config.fields.ConfigError` where there is none.

    Example:
        >>> try:
        ...     checkpoint_file("/nonexistent/run")
        ... except ConfigError as error:
        ...     print(error)
        diagnostics.checkpoint = '/nonexistent/run': no such file or folder
    """
    field = "diagnostics.checkpoint"
    if not isinstance(checkpoint, str) or not checkpoint:
        raise ConfigError(f"{field} = {checkpoint!r}: must be a train.py run folder or its {CHECKPOINT_NAME}, or null")
    path = Path(checkpoint).expanduser()
    if path.is_dir():
        if not (path / CHECKPOINT_NAME).is_file():
            raise ConfigError(f"{field} = {checkpoint!r}: the folder holds no {CHECKPOINT_NAME}")
        return path / CHECKPOINT_NAME
    if not path.is_file():
        raise ConfigError(f"{field} = {checkpoint!r}: no such file or folder")
    return path


def _chunks_within_episodes(cfg):
    d = cfg.diagnostics
    if d.reference_chunks > d.reference_episodes:
        fail(
            "diagnostics.reference_chunks",
            d.reference_chunks,
            f"must be at most diagnostics.reference_episodes = {d.reference_episodes}",
        )


def _distinct_lambdas(cfg):
    lambdas = cfg.diagnostics.lambdas
    if len({float(lam) for lam in lambdas}) != len(lambdas):
        fail("diagnostics.lambdas", lambdas, "must not repeat a lambda")


def _a_snapshot(cfg):
    """A checkpoint that exists, or the fresh policy with a critic to fit."""
    d = cfg.diagnostics
    if d.checkpoint is not None:
        checkpoint_file(d.checkpoint)
    elif d.critic == "checkpoint":
        fail("diagnostics.critic", "checkpoint", "needs diagnostics.checkpoint (a run folder whose model has a V critic)")
    elif not d.fresh:
        raise ConfigError("diagnostics.fresh = false: needs diagnostics.checkpoint, or there is no snapshot to diagnose")


def _stochastic_policy(cfg):
    """The fresh policy of ``algo`` has a score function (an off-policy algo's is deterministic)."""
    if cfg.diagnostics.fresh and algorithm(cfg.algo.name).off_policy:
        fail("algo.name", cfg.algo.name, "a deterministic policy has no score-function gradient: use an on-policy algo")


#: the ``diagnostics`` block; nothing is built or read but the checkpoint file's existence
DIAGNOSTICS = Schema(
    "diagnostics",
    (
        Int("batches", 2),
        Int("episodes_per_batch", 1),
        Int("reference_episodes", 2),
        Int("reference_chunks", 2),
        Real("gamma", 0.0, 1.0, optional=True),
        RealList("lambdas", 0.0, 1.0, allowed="must be a list of numbers in [0, 1], e.g. [0.9, 0.95]"),
        Int("nstep", 1),
        Choice("critic", CRITIC_SOURCES),
        Int("critic_episodes", 2),
        Int("critic_steps", 0),
        Real("critic_lr", 0.0, low_open=True),
        Int("num_envs", 1, optional=True, allowed="must be an integer >= 1"),
        Bool("fresh"),
        Str("out", optional=True, allowed="must be a folder path or null"),
    ),
    (_chunks_within_episodes, _distinct_lambdas, _a_snapshot, _stochastic_policy),
    also=("checkpoint",),
)

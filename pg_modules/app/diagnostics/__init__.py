"""Gradient-variance diagnostics: how much does each advantage choice reduce the variance of the
policy-gradient estimate, and what does it cost in bias?

``python -m pg_modules.app.diagnostics env=cartpole [diagnostics.checkpoint=<train.py run folder>]``
(Hydra, ``conf/diagnostics.yaml`` on top of the whole train config: ``env=``, ``network=``,
``head=``, ``algo=``, ``seed=`` work as for ``train.py``). For a fixed policy snapshot (the
fresh policy initialised from ``seed``, and a checkpoint's when one is given) it

1. collects whole episodes with the snapshot's stochastic policy, no training
   (:mod:`~pg_modules.app.diagnostics.episodes`): ``batches`` independent batches of
   ``episodes_per_batch`` episodes, ``reference_episodes`` for the reference gradient and, for
   ``critic=fit``, ``critic_episodes`` to fit ``V(s)`` on (:mod:`~pg_modules.app.diagnostics.critic`);
2. gives every step a weight ``w_t`` per choice (:mod:`~pg_modules.app.diagnostics.weights`);
3. takes, per batch and choice, the gradient ``g = sum_t grad log pi(a_t|s_t) w_t / episodes``
   (:mod:`~pg_modules.app.diagnostics.gradients`);
4. reports per choice the total variance of ``g`` over the batches (the trace of its covariance),
   that variance relative to the total-return estimator's, the noise-to-signal ratio
   ``trace(Cov) / |mean g|^2``, the cosine between the mean of ``g`` and the reference gradient
   (the mean undiscounted reward-to-go estimate over separate episodes, with its own noise), and
   ``|mean g|`` (:mod:`~pg_modules.app.diagnostics.measure`).

Outputs (``diagnostics.out``, default the Hydra run folder; :mod:`~pg_modules.app.diagnostics.outputs`):
``gradient_variance.md`` (the tables, one per snapshot, and the settings), ``gradient_variance.csv``
and ``gradient_variance.png``. The ``diagnostics`` block's schema is
:data:`~pg_modules.app.diagnostics.schema.DIAGNOSTICS`.

Example (the math of the table, on made-up batch gradients):
    >>> import torch
    >>> grads = torch.tensor([[1.0, 0.0], [3.0, 2.0]])
    >>> stats = gradient_statistics(grads, reference=torch.tensor([1.0, 0.0]))
    >>> stats["total_variance"], round(stats["cosine"], 4), round(stats["mean_norm"], 4)
    (4.0, 0.8944, 2.2361)
"""

from __future__ import annotations

from pg_modules.app.diagnostics.critic import FIT_BATCH, critic_value, fit_value, value_r2
from pg_modules.app.diagnostics.episodes import Episodes, collect_episodes, time_major
from pg_modules.app.diagnostics.gradients import batch_gradients, gradient_statistics, log_prob, reference_gradient
from pg_modules.app.diagnostics.measure import diagnose
from pg_modules.app.diagnostics.outputs import HEADER, OUT_NAME, markdown_table
from pg_modules.app.diagnostics.runner import run
from pg_modules.app.diagnostics.schema import CRITIC_SOURCES, DIAGNOSTICS, checkpoint_file
from pg_modules.app.diagnostics.snapshots import check_snapshot_config, fresh_snapshot, load_snapshot, read_snapshot
from pg_modules.app.diagnostics.weights import CHOICES, AdvantageChoice, choice_weights, choices

__all__ = [
    "CHOICES",
    "CRITIC_SOURCES",
    "DIAGNOSTICS",
    "FIT_BATCH",
    "HEADER",
    "OUT_NAME",
    "AdvantageChoice",
    "Episodes",
    "choices",
    "choice_weights",
    "checkpoint_file",
    "check_snapshot_config",
    "collect_episodes",
    "time_major",
    "log_prob",
    "batch_gradients",
    "gradient_statistics",
    "reference_gradient",
    "fit_value",
    "critic_value",
    "value_r2",
    "diagnose",
    "read_snapshot",
    "fresh_snapshot",
    "load_snapshot",
    "markdown_table",
    "run",
]

"""``algo=online_ac``: the online actor-critic, one update after every env step (batched over the envs),
advantage and critic target from ``algo.estimator`` (TD(0) by default), :class:`~pg_modules.objectives.A2CLoss`.

Example:
    >>> ONLINE_AC.batch_mode, ONLINE_AC.schema.keys() == A2C.schema.keys()
    ('steps', True)
"""

from __future__ import annotations

from pg_modules.app.algorithms.a2c import A2C, a2c_loss
from pg_modules.app.algorithms.base import Algorithm, nstep_within_rollout
from pg_modules.app.config.fields import fail

__all__ = ["ONLINE_AC"]


def _one_step_rollouts(cfg) -> None:
    """algo=online_ac: one update after every env step (longer rollouts are algo=a2c)."""
    if cfg.collector.steps_per_env != 1:
        fail(
            "collector.steps_per_env",
            cfg.collector.steps_per_env,
            "algo=online_ac updates after every env step: use 1 (algo=a2c for longer rollouts)",
        )


ONLINE_AC = Algorithm(
    "online_ac",
    fields=A2C.fields,
    loss=a2c_loss,
    rules=(_one_step_rollouts, nstep_within_rollout),
    batch_mode="steps",
    batch_mode_reason="updates after every env step: use collector.mode=steps",
)

"""The algorithms: one file per ``algo=`` option, and the registry :data:`ALGORITHMS`.

Each file holds one :class:`~pg_modules.app.algorithms.base.Algorithm`: the schema of its ``algo``
block, how it builds its actor, critic and loss from the config, and its traits (off-policy,
epochs of minibatches, the ``collector.mode`` it needs, the critic it trains). The trainers, the
config validation and the diagnostics ask the registry, never an algorithm's name.

To add an algorithm ``x``:

1. its loss in ``pg_modules/objectives/x.py`` (the library: no config, no Hydra);
2. ``pg_modules/app/algorithms/x.py`` with ``X = Algorithm("x", fields=..., loss=...)``;
3. its defaults in ``conf/algo/x.yaml`` (``algo.name: x`` and every key of its ``fields``);
4. one line here: ``X`` in :data:`ALGORITHMS`.

Example:
    >>> from omegaconf import OmegaConf
    >>> list(ALGORITHMS)
    ['reinforce', 'a2c', 'online_ac', 'qac', 'ppo', 'ddpg']
    >>> critic_kind(OmegaConf.create({"name": "qac"}), "discrete")
    'action_value'
    >>> algorithm("sac")
    Traceback (most recent call last):
    ...
    ValueError: algo.name must be one of ('reinforce', 'a2c', 'online_ac', 'qac', 'ppo', 'ddpg'), got 'sac'
"""

from __future__ import annotations

import torch

from pg_modules.app.algorithms.a2c import A2C
from pg_modules.app.algorithms.base import Algorithm
from pg_modules.app.algorithms.ddpg import DDPG
from pg_modules.app.algorithms.online_ac import ONLINE_AC
from pg_modules.app.algorithms.ppo import PPO
from pg_modules.app.algorithms.qac import QAC
from pg_modules.app.algorithms.reinforce import REINFORCE
from pg_modules.app.builders.precision import precision_choice
from pg_modules.app.config.fields import Options

__all__ = ["ALGORITHMS", "ALGO", "Algorithm", "algorithm", "critic_kind", "build_model", "build_loss"]

#: every ``algo=`` option by its ``algo.name``
ALGORITHMS: dict[str, Algorithm] = {algorithm.name: algorithm for algorithm in (REINFORCE, A2C, ONLINE_AC, QAC, PPO, DDPG)}
#: the schema of the ``algo`` group: the option ``algo.name`` picks an algorithm's schema
ALGO = Options("algo", "name", {name: algorithm.schema for name, algorithm in ALGORITHMS.items()})


def algorithm(name: str) -> Algorithm:
    """The algorithm of an ``algo.name``.

    Raises:
        ValueError: ``name`` is not in :data:`ALGORITHMS`.
    """
    if name not in ALGORITHMS:
        raise ValueError(f"algo.name must be one of {tuple(ALGORITHMS)}, got {name!r}")
    return ALGORITHMS[name]


def critic_kind(cfg, action_space: str) -> str | None:
    """Which critic an ``algo`` config trains: ``state_value`` V(s), ``action_value`` Q(s, .) (discrete
    actions), ``state_action_value`` Q(s, a) (continuous), or ``None``."""
    return algorithm(cfg.name).critic_kind(cfg, action_space)


def build_model(cfg, env, device: torch.device | str = "cpu", precision: torch.dtype | None = None):
    """``(actor, critic)`` for a run config on a (batched) env; the critic may be ``None``. The networks
    compute in ``precision``, by default the run's (:func:`~pg_modules.app.builders.precision.precision_choice`)."""
    precision = precision_choice(cfg, env, torch.device(device)).dtype if precision is None else precision
    return algorithm(cfg.algo.name).build_model(cfg, env, precision)


def build_loss(cfg, actor, critic=None):
    """The loss of an ``algo`` config, with its value estimator configured."""
    return algorithm(cfg.name).build_loss(cfg, actor, critic)

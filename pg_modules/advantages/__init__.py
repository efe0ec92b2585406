"""Advantage and return estimators: pure tensor functions (:mod:`.functional`) and
TorchRL-compatible TensorDict modules.

- :class:`MonteCarloReturn`: REINFORCE's return minus a baseline.
- :class:`TD0`, :class:`TD1`, :class:`TDLambda`, :class:`GAE`: TorchRL's estimators of
  the same names (subclasses, same constructor and keys) on our exact log-time scans,
  with a ``critic_target`` switch (``"td"`` or ``"mc"``) and the collector mask.
- :class:`NStep`: the n-step return, which TorchRL lacks.

Example:
    >>> from pg_modules.advantages import GAE, MonteCarloReturn
    >>> estimator = MonteCarloReturn(gamma=0.99, reward_to_go=True, baseline="batch_mean")
    >>> gae = GAE(gamma=0.99, lmbda=0.95, value_network=None, critic_target="mc")
"""

from pg_modules.advantages import functional
from pg_modules.advantages.monte_carlo import BASELINES, MonteCarloReturn
from pg_modules.advantages.temporal_difference import CRITIC_TARGETS, GAE, TD0, TD1, NStep, TDLambda

__all__ = ["functional", "MonteCarloReturn", "BASELINES", "TD0", "TD1", "TDLambda", "GAE", "NStep", "CRITIC_TARGETS"]

"""Advantage and return estimators: pure tensor functions (:mod:`.functional`) and
TorchRL-compatible TensorDict modules.

Example:
    >>> from pg_modules.advantages import MonteCarloReturn
    >>> estimator = MonteCarloReturn(gamma=0.99, reward_to_go=True, baseline="batch_mean")
"""

from pg_modules.advantages import functional
from pg_modules.advantages.monte_carlo import BASELINES, MonteCarloReturn

__all__ = ["functional", "MonteCarloReturn", "BASELINES"]

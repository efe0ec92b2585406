"""Advantage and return estimators: pure tensor functions (:mod:`.functional`) and
TorchRL-compatible TensorDict modules.

- :class:`MonteCarloReturn`: REINFORCE's return minus a baseline.
- :class:`TD0`, :class:`TD1`, :class:`TDLambda`, :class:`GAE`: TorchRL's estimators of
  the same names (subclasses, same constructor and keys) on our exact log-time scans,
  with a ``critic_target`` switch (``"td"`` or ``"mc"``) and the collector mask.
- :class:`NStep`: the n-step return, which TorchRL lacks.

``TD0Estimator``, ``TD1Estimator`` and ``TDLambdaEstimator`` are the same classes under TorchRL's
names (``from pg_modules.advantages import TD0Estimator`` where ``torchrl.objectives.value``
was), and :mod:`.functional` has TorchRL's functional names, ``vec_*`` included.

Example:
    >>> from pg_modules.advantages import GAE, MonteCarloReturn
    >>> estimator = MonteCarloReturn(gamma=0.99, reward_to_go=True, baseline="batch_mean")
    >>> gae = GAE(gamma=0.99, lmbda=0.95, value_network=None, critic_target="mc")
    >>> from pg_modules.advantages import TD0Estimator
    >>> TD0Estimator is TD0
    True
"""

from pg_modules.advantages import functional
from pg_modules.advantages.monte_carlo import BASELINES, MonteCarloReturn
from pg_modules.advantages.temporal_difference import CRITIC_TARGETS, GAE, TD0, TD1, NStep, TDLambda

#: TorchRL's names of the TD estimators
TD0Estimator, TD1Estimator, TDLambdaEstimator = TD0, TD1, TDLambda

__all__ = [
    "functional",
    "MonteCarloReturn",
    "BASELINES",
    "TD0",
    "TD1",
    "TDLambda",
    "TD0Estimator",
    "TD1Estimator",
    "TDLambdaEstimator",
    "GAE",
    "NStep",
    "CRITIC_TARGETS",
]

"""pg_modules: policy-gradient building blocks for TorchRL.

Subpackages: :mod:`pg_modules.advantages` (returns and advantages),
:mod:`pg_modules.objectives` (losses), :mod:`pg_modules.modules` (actor heads, critics,
networks), :mod:`pg_modules.envs` (environment factory), :mod:`pg_modules.trainers`.
"""

__version__ = "0.1.0"

"""pg_modules: policy-gradient building blocks for TorchRL.

Subpackages: :mod:`pg_modules.advantages` (returns and advantages),
:mod:`pg_modules.objectives` (losses), :mod:`pg_modules.modules` (actor heads, critics,
networks), :mod:`pg_modules.envs` (vector envs, transforms). They import nothing of Hydra or of
the application: :mod:`pg_modules.app` (``train.py``'s run, trainers, config schemas, sweeps,
report, diagnostics) sits on top of them.

The main names of each are importable from here too (``from pg_modules import ClipPPOLoss,
GAE``); each is imported on first use, so ``import pg_modules`` loads neither torch nor
TorchRL. :data:`__all__` is the list; ``docs/composing.md`` shows them inside TorchRL's own
loops, trainer and losses.

Example:
    >>> import pg_modules
    >>> pg_modules.ClipPPOLoss is pg_modules.objectives.ClipPPOLoss
    True
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__version__ = "0.1.0"

#: the subpackages, in dependency order
SUBPACKAGES = ("advantages", "objectives", "modules", "envs")

#: public name -> the subpackage it comes from (each in that subpackage's ``__all__``)
_EXPORTS = {
    # losses: drop-ins for torchrl.objectives' classes of the same names (QActorCriticLoss is ours)
    **dict.fromkeys(
        (
            "ReinforceLoss",
            "A2CLoss",
            "PPOLoss",
            "ClipPPOLoss",
            "QActorCriticLoss",
            "DPGLoss",
            "DDPGLoss",
            "SoftUpdate",
            "total_loss",
        ),
        "objectives",
    ),
    # returns and advantages: TorchRL's estimators of the same names, plus NStep and MonteCarloReturn
    # (TD0Estimator, TD1Estimator, TDLambdaEstimator: TorchRL's names of TD0, TD1, TDLambda)
    **dict.fromkeys(
        ("MonteCarloReturn", "TD0", "TD1", "TDLambda", "TD0Estimator", "TD1Estimator", "TDLambdaEstimator", "GAE", "NStep"),
        "advantages",
    ),
    # actor heads, critics and networks
    **dict.fromkeys(
        (
            "categorical_actor",
            "bernoulli_actor",
            "gaussian_actor",
            "tanh_normal_actor",
            "deterministic_actor",
            "value_critic",
            "action_value_critic",
            "state_action_value_critic",
            "mlp",
        ),
        "modules",
    ),
    # environments
    **dict.fromkeys(("GymVectorEnv", "AleVectorEnv"), "envs"),
}

__all__ = [*SUBPACKAGES, *_EXPORTS]


def __getattr__(name: str):
    """Imports a subpackage, or the subpackage that defines ``name``, on first use (PEP 562)."""
    if name in SUBPACKAGES:
        return importlib.import_module(f"{__name__}.{name}")
    subpackage = _EXPORTS.get(name)
    if subpackage is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{subpackage}"), name)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # for type checkers and IDEs only: at run time the names load lazily
    from pg_modules import advantages, envs, modules, objectives
    from pg_modules.advantages import (
        GAE,
        TD0,
        TD1,
        MonteCarloReturn,
        NStep,
        TD0Estimator,
        TD1Estimator,
        TDLambda,
        TDLambdaEstimator,
    )
    from pg_modules.envs import AleVectorEnv, GymVectorEnv
    from pg_modules.modules import (
        action_value_critic,
        bernoulli_actor,
        categorical_actor,
        deterministic_actor,
        gaussian_actor,
        mlp,
        state_action_value_critic,
        tanh_normal_actor,
        value_critic,
    )
    from pg_modules.objectives import (
        A2CLoss,
        ClipPPOLoss,
        DDPGLoss,
        DPGLoss,
        PPOLoss,
        QActorCriticLoss,
        ReinforceLoss,
        SoftUpdate,
        total_loss,
    )

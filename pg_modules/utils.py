"""Small helpers shared by the losses and the estimators.

Example:
    >>> from torch import nn
    >>> from tensordict import TensorDict
    >>> layer = nn.Linear(2, 1)
    >>> params = TensorDict.from_module(layer).detach().zero_()
    >>> with with_params(layer, params):
    ...     float(layer.weight.detach().sum())
    0.0
"""

from __future__ import annotations

from contextlib import nullcontext

from tensordict import TensorDictBase
from torch import nn

__all__ = ["with_params"]


def with_params(module: nn.Module, params: TensorDictBase | None):
    """Context in which ``module`` runs with ``params`` (functional call); its own when ``None``.

    The one place for TorchRL's functional-parameters boilerplate
    (``params.to_module(module) if functional else nullcontext()``).
    """
    return nullcontext() if params is None else params.to_module(module)

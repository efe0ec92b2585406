"""Loss modules (TorchRL :class:`~torchrl.objectives.LossModule` subclasses), one per file.

Example:
    >>> from pg_modules.objectives import ReinforceLoss, total_loss
"""

from pg_modules.objectives.common import LOSS_PREFIX, PolicyGradientLoss, total_loss
from pg_modules.objectives.reinforce import ReinforceLoss

__all__ = ["PolicyGradientLoss", "ReinforceLoss", "total_loss", "LOSS_PREFIX"]

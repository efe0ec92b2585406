"""Loss modules (TorchRL :class:`~torchrl.objectives.LossModule` subclasses), one per file.

``ReinforceLoss``, ``A2CLoss``, ``PPOLoss`` and ``ClipPPOLoss`` are drop-ins for TorchRL's
classes of the same name (arguments, defaults, keys, outputs); ``QActorCriticLoss`` is ours;
``DPGLoss`` (also named ``DDPGLoss``) is TorchRL's ``DDPGLoss``, and ``SoftUpdate`` TorchRL's
target updater in one fused call.

Example:
    >>> from pg_modules.objectives import A2CLoss, ClipPPOLoss, DDPGLoss, DPGLoss, QActorCriticLoss, ReinforceLoss, total_loss
"""

from pg_modules.objectives.a2c import A2CLoss
from pg_modules.objectives.base import LOSS_NAMES, LOSS_PREFIX, PolicyGradientLoss, estimator_class, total_loss
from pg_modules.objectives.dpg import DDPGLoss, DPGLoss, SoftUpdate
from pg_modules.objectives.ppo import ClipPPOLoss, PPOLoss
from pg_modules.objectives.qac import QActorCriticLoss, SarsaTarget
from pg_modules.objectives.reinforce import ReinforceLoss

__all__ = [
    "PolicyGradientLoss",
    "ReinforceLoss",
    "A2CLoss",
    "PPOLoss",
    "ClipPPOLoss",
    "QActorCriticLoss",
    "SarsaTarget",
    "DPGLoss",
    "DDPGLoss",
    "SoftUpdate",
    "estimator_class",
    "total_loss",
    "LOSS_PREFIX",
    "LOSS_NAMES",
]

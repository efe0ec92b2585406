"""State-value critics as TorchRL :class:`~torchrl.modules.ValueOperator` s.

Example:
    >>> import torch
    >>> from torch import nn
    >>> from tensordict import TensorDict
    >>> critic = value_critic(nn.Linear(4, 1))
    >>> critic(TensorDict({"observation": torch.zeros(3, 4)}, [3]))["state_value"].shape
    torch.Size([3, 1])
"""

from __future__ import annotations

from torch import nn
from torchrl.modules import ValueOperator

__all__ = ["value_critic"]


def value_critic(net: nn.Module, in_key="observation") -> ValueOperator:
    """``V(s)``: ``net`` maps the observation to one value, written as ``"state_value"``."""
    return ValueOperator(net, in_keys=[in_key], out_keys=["state_value"])

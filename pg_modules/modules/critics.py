"""Critics as TorchRL :class:`~torchrl.modules.ValueOperator` s, under TorchRL's default keys.

=================================  ============================  ===========================
critic                             reads                         writes
=================================  ============================  ===========================
:func:`value_critic`               ``"observation"``             ``"state_value"`` ``[*B, 1]``
:func:`action_value_critic`        ``"observation"``             ``"action_value"`` ``[*B, n]``
:func:`state_action_value_critic`  ``"observation"``, ``"action"``  ``"state_action_value"`` ``[*B, 1]``
=================================  ============================  ===========================

The first is ``V(s)`` (REINFORCE baselines, A2C, PPO); the second ``Q(s, .)`` for
discrete actions, one output per action (TorchRL's DQN key); the third ``Q(s, a)`` for
continuous actions, on the concatenated observation and action (TorchRL's DDPG/SAC key).

Example:
    >>> import torch
    >>> from torch import nn
    >>> from tensordict import TensorDict
    >>> critic = value_critic(nn.Linear(4, 1))
    >>> critic(TensorDict({"observation": torch.zeros(3, 4)}, [3]))["state_value"].shape
    torch.Size([3, 1])
"""

from __future__ import annotations

from collections.abc import Sequence

from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import ValueOperator

from pg_modules.modules.networks import ConcatInputs

__all__ = ["CRITIC_KINDS", "value_critic", "action_value_critic", "state_action_value_critic"]

#: What a critic estimates; each is also the key it writes by default (TorchRL's names).
CRITIC_KINDS = ("state_value", "action_value", "state_action_value")


def value_critic(net: nn.Module, in_key: NestedKey = "observation", *, out_key: NestedKey = "state_value") -> ValueOperator:
    """``V(s)``: ``net`` maps the observation to one value.

    Args:
        net (nn.Module): the network, one output.
        in_key (NestedKey, optional): the observation key. Defaults to ``"observation"``.
        out_key (NestedKey, optional): the key written. Defaults to ``"state_value"``.

    Returns:
        A :class:`~torchrl.modules.ValueOperator` writing ``[*B, 1]``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> critic = value_critic(nn.Linear(4, 1), "obs", out_key="v")
        >>> critic(TensorDict({"obs": torch.zeros(2, 4)}, [2]))["v"].shape
        torch.Size([2, 1])
    """
    return ValueOperator(net, in_keys=[in_key], out_keys=[out_key])


def action_value_critic(
    net: nn.Module, in_key: NestedKey = "observation", *, out_key: NestedKey = "action_value"
) -> ValueOperator:
    """``Q(s, .)`` for ``n`` discrete actions: ``net`` maps the observation to ``n`` values.

    The value of a taken action is ``action_value.gather(-1, index)`` (or ``(action_value * one_hot).sum(-1)``).

    Args:
        net (nn.Module): the network, ``n`` outputs.
        in_key (NestedKey, optional): the observation key. Defaults to ``"observation"``.
        out_key (NestedKey, optional): the key written. Defaults to ``"action_value"``.

    Returns:
        A :class:`~torchrl.modules.ValueOperator` writing ``[*B, n]``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> critic = action_value_critic(nn.Linear(4, 3))
        >>> critic(TensorDict({"observation": torch.zeros(2, 4)}, [2]))["action_value"].shape
        torch.Size([2, 3])
    """
    return ValueOperator(net, in_keys=[in_key], out_keys=[out_key])


def state_action_value_critic(
    net: nn.Module,
    in_keys: Sequence[NestedKey] = ("observation", "action"),
    *,
    out_key: NestedKey = "state_action_value",
) -> ValueOperator:
    """``Q(s, a)`` for continuous (or one-hot) actions: ``net`` maps ``cat(observation, action)`` to one value.

    Args:
        net (nn.Module): the network, ``obs_dim + action_dim`` inputs, one output.
        in_keys (sequence of NestedKey, optional): concatenated along the last dim in their order.
            Defaults to ``("observation", "action")``.
        out_key (NestedKey, optional): the key written. Defaults to ``"state_action_value"``.

    Returns:
        A :class:`~torchrl.modules.ValueOperator` writing ``[*B, 1]``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> critic = state_action_value_critic(nn.Linear(4 + 2, 1))
        >>> td = TensorDict({"observation": torch.zeros(5, 4), "action": torch.zeros(5, 2)}, [5])
        >>> critic(td)["state_action_value"].shape
        torch.Size([5, 1])
    """
    return ValueOperator(ConcatInputs(net), in_keys=list(in_keys), out_keys=[out_key])

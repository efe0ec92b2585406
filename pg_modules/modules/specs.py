"""Action specs as the heads read them: one env's spec, with a batched env's batch dims dropped.

An action is a scalar index for ``Categorical``, a vector for ``OneHot``, ``Bounded`` and
``Unbounded``; every dim before it is a batch dim. So a head takes one env's spec
(``env.action_spec_unbatched``) or a batched env's (``env.action_spec``) alike.

Example:
    >>> from torchrl.data import Bounded, Categorical
    >>> unbatch_action_spec(Categorical(3, shape=(8,)))[0]
    torch.Size([8])
    >>> continuous_action_spec(Bounded(-1, 1, (8, 2)), "gaussian").shape
    torch.Size([2])
"""

from __future__ import annotations

import torch
from torchrl.data import Binary, Bounded, Categorical, MultiCategorical, MultiOneHot, OneHot, TensorSpec, Unbounded

__all__ = ["unbatch_action_spec", "discrete_action_spec", "continuous_action_spec"]


def unbatch_action_spec(spec: TensorSpec) -> tuple[torch.Size, TensorSpec]:
    """Splits an action spec, batched (``env.action_spec``) or not, into its batch shape and one env's spec.

    Args:
        spec (TensorSpec): a ``Categorical``, ``OneHot`` or float ``Bounded`` / ``Unbounded`` action spec.

    Returns:
        ``(batch_shape, one env's spec)``. Raises ``ValueError`` for specs no head can produce
        (multi-discrete, binary, integer boxes) and for a batched ``Bounded`` spec whose bounds
        differ across envs.

    Example:
        >>> from torchrl.data import Bounded, Categorical
        >>> unbatch_action_spec(Categorical(3, shape=(8,)))[0]
        torch.Size([8])
        >>> batch, spec = unbatch_action_spec(Bounded(-1, 1, (8, 2)))
        >>> batch, spec.shape
        (torch.Size([8]), torch.Size([2]))
    """
    if isinstance(spec, (MultiOneHot, MultiCategorical, Binary)):
        raise ValueError(
            f"{type(spec).__name__} action specs are not supported: one Categorical or OneHot action, or a float vector"
        )
    if isinstance(spec, Categorical):
        event_ndim = 0
    elif isinstance(spec, OneHot) or (isinstance(spec, (Bounded, Unbounded)) and spec.dtype.is_floating_point):
        event_ndim = 1
        if spec.ndim < 1:
            raise ValueError(f"a {type(spec).__name__} action spec needs an action dimension, got shape {tuple(spec.shape)}")
    else:
        raise ValueError(f"unsupported action spec {type(spec).__name__}: use Categorical, OneHot, Bounded or Unbounded (float)")
    batch_ndim = spec.ndim - event_ndim
    batch_shape = spec.shape[:batch_ndim]
    if batch_ndim == 0:
        return batch_shape, spec
    single = spec[(0,) * batch_ndim]
    if isinstance(spec, Bounded) and not (
        (spec.space.low == single.space.low).all() and (spec.space.high == single.space.high).all()
    ):
        raise ValueError("the batched Bounded action spec has different bounds across envs: pass one env's spec")
    return batch_shape, single


def discrete_action_spec(spec: TensorSpec, head: str) -> tuple[TensorSpec, bool]:
    """One env's ``Categorical`` or ``OneHot`` spec for the discrete head ``head``.

    Args:
        spec (TensorSpec): one env's or a batched env's action spec.
        head (str): the head's name, for the error message.

    Returns:
        ``(one env's spec, whether its actions are one-hot)``; ``ValueError`` for another spec.

    Example:
        >>> from torchrl.data import OneHot
        >>> discrete_action_spec(OneHot(3, shape=(4, 3)), "categorical")[1]
        True
    """
    _, spec = unbatch_action_spec(spec)
    if not isinstance(spec, (Categorical, OneHot)):
        raise ValueError(f"head={head} needs a Categorical or OneHot action spec, got {type(spec).__name__}")
    return spec, isinstance(spec, OneHot)


def continuous_action_spec(spec: TensorSpec, head: str) -> TensorSpec:
    """One env's ``Bounded`` or ``Unbounded`` spec for the continuous head ``head``.

    Args:
        spec (TensorSpec): one env's or a batched env's action spec.
        head (str): the head's name, for the error message.

    Returns:
        One env's spec; ``ValueError`` for another spec.

    Example:
        >>> from torchrl.data import Unbounded
        >>> continuous_action_spec(Unbounded((2,)), "gaussian").shape
        torch.Size([2])
    """
    _, spec = unbatch_action_spec(spec)
    if not isinstance(spec, (Bounded, Unbounded)):
        raise ValueError(f"head={head} needs a Bounded or Unbounded action spec, got {type(spec).__name__}")
    return spec

"""Plain ``nn.Module`` networks that the actor heads and critics wrap.

Example:
    >>> import torch
    >>> net = karpathy_net(out_features=1)
    >>> net(torch.zeros(4, 1, 80, 80)).shape
    torch.Size([4, 1])
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torchrl.modules import MLP

__all__ = ["ACTIVATIONS", "mlp", "karpathy_net", "atari_cnn", "FlattenBatch", "ToFloat", "ConcatInputs", "split_output_layer"]

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}


def mlp(in_features: int, out_features: int, hidden: Sequence[int] = (64, 64), activation: str = "tanh") -> nn.Module:
    """Fully connected network on flat observations (TorchRL's :class:`~torchrl.modules.MLP`).

    Example:
        >>> mlp(4, 2, hidden=[32])(torch.zeros(3, 4)).shape
        torch.Size([3, 2])
    """
    return MLP(
        in_features=in_features,
        out_features=out_features,
        num_cells=list(hidden),
        activation_class=ACTIVATIONS[activation],
    )


def karpathy_net(out_features: int = 1, hidden: int = 200, in_shape: Sequence[int] = (1, 80, 80)) -> nn.Module:
    """Karpathy's Pong policy network: flatten the 80x80 difference frame, one ReLU layer.

    With ``hidden=200`` and one output it has 6400*200 + 200 + 200 + 1 (about 1.3M)
    parameters, Xavier-initialised as in ``pg-pong.py``. No bias on the hidden layer in
    the original; we keep biases (they start at zero).

    Example:
        >>> sum(p.numel() for p in karpathy_net().parameters())
        1280401
    """
    in_features = int(torch.Size(in_shape).numel())
    net = nn.Sequential(
        ToFloat(),
        nn.Flatten(-len(in_shape)),
        nn.Linear(in_features, hidden),
        nn.ReLU(),
        nn.Linear(hidden, out_features),
    )
    for layer in (net[2], net[4]):
        nn.init.xavier_normal_(layer.weight)
        nn.init.zeros_(layer.bias)
    return net


def atari_cnn(out_features: int, in_shape: Sequence[int] = (1, 80, 80), hidden: int = 256) -> nn.Module:
    """Small Atari CNN (Nature-DQN style convolutions) on channel-first frames.

    Example:
        >>> atari_cnn(2)(torch.zeros(5, 1, 80, 80)).shape
        torch.Size([5, 2])
    """
    channels = in_shape[0]
    convs = nn.Sequential(
        nn.Conv2d(channels, 16, kernel_size=8, stride=4),
        nn.ReLU(),
        nn.Conv2d(16, 32, kernel_size=4, stride=2),
        nn.ReLU(),
        nn.Flatten(-3),
    )
    with torch.no_grad():
        flat = convs(torch.zeros(1, *in_shape)).shape[-1]
    net = nn.Sequential(convs, nn.Linear(flat, hidden), nn.ReLU(), nn.Linear(hidden, out_features))
    return FlattenBatch(net, event_dims=len(in_shape))


class FlattenBatch(nn.Module):
    """Runs ``module`` on ``[N, *event]`` inputs for any number of leading batch dims.

    Convolutions take one batch dimension; collected data is ``[*B, T, C, H, W]``.

    Example:
        >>> FlattenBatch(nn.Conv2d(1, 2, 3), event_dims=3)(torch.zeros(2, 5, 1, 8, 8)).shape
        torch.Size([2, 5, 2, 6, 6])
    """

    def __init__(self, module: nn.Module, event_dims: int):
        super().__init__()
        self.module = module
        self.event_dims = event_dims

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = ToFloat()(x)
        batch = x.shape[: x.ndim - self.event_dims]
        out = self.module(x.reshape(-1, *x.shape[x.ndim - self.event_dims :]))
        return out.reshape(*batch, *out.shape[1:])


class ToFloat(nn.Module):
    """Casts integer observations (Pong's int8 difference frames) to the default float dtype.

    Example:
        >>> ToFloat()(torch.tensor([-1, 0, 1], dtype=torch.int8))
        tensor([-1.,  0.,  1.])
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x if x.is_floating_point() else x.to(torch.get_default_dtype())


class ConcatInputs(nn.Module):
    """Concatenates its inputs along the last dimension, then runs ``module`` on the result.

    What a state-action critic needs: :class:`~torchrl.modules.ValueOperator` passes one
    tensor per in-key (``observation``, ``action``). Integer inputs (one-hot actions) are
    cast to the default float dtype first.

    Example:
        >>> ConcatInputs(nn.Linear(5, 1))(torch.zeros(3, 4), torch.zeros(3, 1)).shape
        torch.Size([3, 1])
    """

    def __init__(self, module: nn.Module):
        super().__init__()
        self.module = module

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.module(torch.cat([ToFloat()(x) for x in inputs], dim=-1))


def split_output_layer(net: nn.Module) -> tuple[nn.Module, nn.Linear]:
    """Splits a network built here into its trunk (all but the last layer) and its output ``Linear``.

    Works on :func:`mlp` (also behind the frame-flattening ``nn.Sequential`` of the
    factory), :func:`karpathy_net` and :func:`atari_cnn`: ``trunk(x)`` returns the last
    hidden features and ``head(trunk(x)) == net(x)``, with the same parameters.

    Example:
        >>> trunk, head = split_output_layer(mlp(4, 2, hidden=[32, 16]))
        >>> trunk(torch.zeros(3, 4)).shape, head.in_features
        (torch.Size([3, 16]), 16)
    """
    if isinstance(net, FlattenBatch):
        trunk, head = split_output_layer(net.module)
        return FlattenBatch(trunk, net.event_dims), head
    if isinstance(net, nn.Sequential) and len(net) > 1:
        *layers, last = list(net)
        if isinstance(last, nn.Linear):
            return nn.Sequential(*layers), last
        if isinstance(last, (nn.Sequential, FlattenBatch)):
            trunk, head = split_output_layer(last)
            return nn.Sequential(*layers, trunk), head
    raise ValueError(f"no hidden layer to share in {type(net).__name__}: a trunk needs at least one hidden layer")

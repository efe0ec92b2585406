"""Plain ``nn.Module`` networks that the actor heads and critics wrap.

Example:
    >>> import torch
    >>> net = karpathy_net(out_features=1)
    >>> net(torch.zeros(4, 1, 80, 80)).shape
    torch.Size([4, 1])
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn
from torchrl.modules import MLP

__all__ = [
    "ACTIVATIONS",
    "POLICY_GAIN",
    "VALUE_GAIN",
    "MLP_INITS",
    "mlp",
    "orthogonal_mlp_",
    "karpathy_net",
    "atari_cnn",
    "nature_cnn",
    "orthogonal_init_",
    "FlattenBatch",
    "ToFloat",
    "Scale",
    "ConcatInputs",
    "split_output_layer",
]

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}
#: orthogonal-init gains of the output layer (CleanRL / SB3 / OpenAI baselines): a policy
#: head starts near-uniform (gain 0.01), a value head at unit scale
POLICY_GAIN = 0.01
VALUE_GAIN = 1.0


def mlp(in_features: int, out_features: int, hidden: Sequence[int] = (64, 64), activation: str = "tanh") -> nn.Module:
    """Fully connected network on flat observations (TorchRL's :class:`~torchrl.modules.MLP`).

    Args:
        in_features (int): input size.
        out_features (int): output size.
        hidden (sequence of int, optional): hidden layer sizes. Defaults to ``(64, 64)``.
        activation (str, optional): a key of :data:`ACTIVATIONS`. Defaults to ``"tanh"``.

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


#: ``network.init`` of an ``mlp``
MLP_INITS = ("default", "orthogonal")


def orthogonal_mlp_(net: nn.Module, output_gain: float) -> nn.Module:
    """SB3's ``ortho_init`` and CleanRL's ``layer_init`` on an MLP, in place: orthogonal weights
    with gain ``sqrt(2)`` on the hidden layers and ``output_gain`` on the output layer, zero
    biases. Returns ``net``.

    Example:
        >>> net = orthogonal_mlp_(mlp(4, 2, hidden=[8]), POLICY_GAIN)
        >>> float(net[-1].weight.abs().max()) < 0.01
        True
    """
    layers = [m for m in net.modules() if isinstance(m, nn.Linear)]
    for layer in layers[:-1]:
        orthogonal_init_(layer, math.sqrt(2))
    orthogonal_init_(layers[-1], output_gain)
    return net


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
        assert isinstance(layer, nn.Linear)
        nn.init.xavier_normal_(layer.weight)
        nn.init.zeros_(layer.bias)
    return net


def atari_cnn(out_features: int, in_shape: Sequence[int] = (1, 80, 80), hidden: int = 256) -> nn.Module:
    """Small Atari CNN (Nature-DQN style convolutions) on channel-first frames, any number of batch dims.

    Args:
        out_features (int): output size.
        in_shape (sequence of int, optional): one frame stack's shape. Defaults to ``(1, 80, 80)``.
        hidden (int, optional): the dense layer's size. Defaults to 256.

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
    return FlattenBatch(_dense_head(convs, in_shape, hidden, out_features), event_dims=len(in_shape))


def _dense_head(convs: nn.Module, in_shape: Sequence[int], hidden: int, out_features: int) -> nn.Sequential:
    """``convs`` then Linear(flat, ``hidden``) - ReLU - Linear(``hidden``, ``out_features``), ``flat`` measured on ``in_shape``."""
    with torch.no_grad():
        flat = convs(torch.zeros(1, *in_shape)).shape[-1]
    return nn.Sequential(convs, nn.Linear(flat, hidden), nn.ReLU(), nn.Linear(hidden, out_features))


def nature_cnn(
    out_features: int, in_shape: Sequence[int] = (4, 84, 84), hidden: int = 512, output_gain: float = VALUE_GAIN
) -> nn.Module:
    """The Nature-DQN network (Mnih et al. 2015), as CleanRL's and SB3's Atari A2C/PPO use it.

    ``x / 255`` (frames of 0..255 pixel values, uint8 or float; cast to float first), then
    Conv(C, 32, 8, stride 4) - ReLU - Conv(32, 64, 4, stride 2) - ReLU - Conv(64, 64, 3,
    stride 1) - ReLU - Flatten - Linear(3136, ``hidden``) - ReLU - Linear(``hidden``,
    ``out_features``) on ``[*B, 4, 84, 84]`` stacks (3136 = 64 x 7 x 7; other frame sizes
    get their own flat size). Orthogonal init, zero biases: gain ``sqrt(2)`` on the hidden
    layers, ``output_gain`` on the output layer (:data:`POLICY_GAIN` for a policy,
    :data:`VALUE_GAIN` for a value; the factory picks it). Any number of batch dims
    (:class:`FlattenBatch`); :func:`split_output_layer` splits off the output layer for a
    shared trunk. About 1.68M parameters with ``hidden=512`` (95% in the first Linear).

    Example:
        >>> net = nature_cnn(6, output_gain=POLICY_GAIN)
        >>> net(torch.zeros(2, 5, 4, 84, 84, dtype=torch.uint8)).shape
        torch.Size([2, 5, 6])
        >>> sum(p.numel() for p in nature_cnn(1).parameters())
        1684641
    """
    channels = in_shape[0]
    convs = nn.Sequential(
        Scale(1 / 255),
        nn.Conv2d(channels, 32, kernel_size=8, stride=4),
        nn.ReLU(),
        nn.Conv2d(32, 64, kernel_size=4, stride=2),
        nn.ReLU(),
        nn.Conv2d(64, 64, kernel_size=3, stride=1),
        nn.ReLU(),
        nn.Flatten(-3),
    )
    net = _dense_head(convs, in_shape, hidden, out_features)
    for layer in (convs[1], convs[3], convs[5], net[1]):
        orthogonal_init_(layer, math.sqrt(2))
    orthogonal_init_(net[3], output_gain)
    return FlattenBatch(net, event_dims=len(in_shape))


def orthogonal_init_(layer: nn.Module, gain: float) -> nn.Module:
    """Orthogonal weights with ``gain``, zero bias (in place); returns ``layer``.

    Example:
        >>> layer = orthogonal_init_(nn.Linear(8, 8), 1.0)
        >>> torch.allclose(layer.weight @ layer.weight.T, torch.eye(8), atol=1e-5), layer.bias.abs().max().item()
        (True, 0.0)
    """
    weight = layer.weight
    assert isinstance(weight, torch.Tensor)
    nn.init.orthogonal_(weight, gain)
    bias = layer.bias
    if bias is not None:
        assert isinstance(bias, torch.Tensor)
        nn.init.zeros_(bias)
    return layer


class Scale(nn.Module):
    """Multiplies its input by a constant (``x / 255`` for pixel frames), casting integers to float first.

    Example:
        >>> Scale(1 / 255)(torch.tensor([0, 255], dtype=torch.uint8))
        tensor([0., 1.])
    """

    def __init__(self, factor: float):
        super().__init__()
        self.factor = factor

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ToFloat()(x) * self.factor

    def extra_repr(self) -> str:
        return f"factor={self.factor:.6g}"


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
        x = to_float(x)
        batch = x.shape[: x.ndim - self.event_dims]
        out = self.module(x.reshape(-1, *x.shape[x.ndim - self.event_dims :]))
        return out.reshape(*batch, *out.shape[1:])


class ToFloat(nn.Module):
    """Casts integer observations (Pong's int8 difference frames) to the default float dtype.

    Under autocast (:class:`~pg_modules.modules.precision.Autocast`) they go straight to the
    autocast dtype, which the next layer would cast them to anyway (integers up to 256 are
    exact in bfloat16).

    Example:
        >>> ToFloat()(torch.tensor([-1, 0, 1], dtype=torch.int8))
        tensor([-1.,  0.,  1.])
        >>> with torch.autocast("cpu", dtype=torch.bfloat16):
        ...     ToFloat()(torch.tensor([0, 255], dtype=torch.uint8)).dtype
        torch.bfloat16
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return to_float(x)


def to_float(x: torch.Tensor) -> torch.Tensor:
    """:class:`ToFloat`'s cast as a function (no module built per call)."""
    if x.is_floating_point():
        return x
    device_type = x.device.type
    if torch.is_autocast_enabled(device_type):
        return x.to(torch.get_autocast_dtype(device_type))
    return x.to(torch.get_default_dtype())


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
        return self.module(torch.cat([to_float(x) for x in inputs], dim=-1))


def split_output_layer(net: nn.Module) -> tuple[nn.Module, nn.Linear]:
    """Splits a network built here into its trunk (all but the last layer) and its output ``Linear``.

    Works on :func:`mlp` (also behind the frame-flattening ``nn.Sequential`` of the
    factory), :func:`karpathy_net`, :func:`atari_cnn` and :func:`nature_cnn`: ``trunk(x)``
    returns the last hidden features and ``head(trunk(x)) == net(x)``, with the same parameters.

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

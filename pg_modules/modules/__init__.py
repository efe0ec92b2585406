"""Actor heads, critics and networks (TorchRL modules).

Example:
    >>> from pg_modules.modules import HEADS
    >>> HEADS
    ('categorical', 'bernoulli', 'gaussian', 'tanh_normal')
"""

from pg_modules.modules.actors import (
    CONTINUOUS_HEADS,
    DISCRETE_HEADS,
    HEADS,
    SIGMA_MODES,
    BernoulliAction,
    GaussianScale,
    bernoulli_actor,
    categorical_actor,
    gaussian_actor,
    tanh_normal_actor,
)
from pg_modules.modules.critics import value_critic
from pg_modules.modules.factory import NETWORKS, build_actor, build_critic, build_network
from pg_modules.modules.networks import FlattenBatch, atari_cnn, karpathy_net, mlp

__all__ = [
    "HEADS",
    "DISCRETE_HEADS",
    "CONTINUOUS_HEADS",
    "SIGMA_MODES",
    "NETWORKS",
    "BernoulliAction",
    "GaussianScale",
    "FlattenBatch",
    "categorical_actor",
    "bernoulli_actor",
    "gaussian_actor",
    "tanh_normal_actor",
    "value_critic",
    "mlp",
    "karpathy_net",
    "atari_cnn",
    "build_network",
    "build_actor",
    "build_critic",
]

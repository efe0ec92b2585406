"""Actor heads, critics and networks (TorchRL modules).

Example:
    >>> from pg_modules.modules import CRITIC_KINDS, HEADS
    >>> HEADS
    ('categorical', 'bernoulli', 'gaussian', 'tanh_normal')
    >>> CRITIC_KINDS
    ('state_value', 'action_value', 'state_action_value')
"""

from pg_modules.modules.actors import (
    CONTINUOUS_HEADS,
    DISCRETE_HEADS,
    HEAD_BUILDERS,
    HEADS,
    SIGMA_MODES,
    bernoulli_actor,
    categorical_actor,
    gaussian_actor,
    head_output_features,
    tanh_normal_actor,
)
from pg_modules.modules.collection import (
    CategoricalSampler,
    GaussianExplorationSampler,
    collection_policy,
    noisy_collection_policy,
)
from pg_modules.modules.critics import CRITIC_KINDS, action_value_critic, state_action_value_critic, value_critic
from pg_modules.modules.deterministic import (
    NOISES,
    EpisodeStart,
    TanhBounds,
    action_half_range,
    deterministic_actor,
    exploration_noise,
    exploration_policy,
)
from pg_modules.modules.distributions import BernoulliAction, ClippedNormal, GaussianScale, OneHotCategoricalAction
from pg_modules.modules.networks import (
    ACTIVATIONS,
    POLICY_GAIN,
    VALUE_GAIN,
    ConcatInputs,
    FlattenBatch,
    atari_cnn,
    karpathy_net,
    mlp,
    nature_cnn,
    orthogonal_init_,
    split_output_layer,
)
from pg_modules.modules.precision import PRECISIONS, Autocast, autocast, is_autocast, resolve_precision
from pg_modules.modules.specs import unbatch_action_spec

__all__ = [
    # heads (actors.py) and their distributions (distributions.py)
    "HEADS",
    "DISCRETE_HEADS",
    "CONTINUOUS_HEADS",
    "SIGMA_MODES",
    "HEAD_BUILDERS",
    "categorical_actor",
    "bernoulli_actor",
    "gaussian_actor",
    "tanh_normal_actor",
    "head_output_features",
    "BernoulliAction",
    "ClippedNormal",
    "OneHotCategoricalAction",
    "GaussianScale",
    "unbatch_action_spec",
    # DPG's actor and noise (deterministic.py)
    "NOISES",
    "deterministic_actor",
    "TanhBounds",
    "action_half_range",
    "exploration_noise",
    "EpisodeStart",
    "exploration_policy",
    # lean collection policies (collection.py)
    "CategoricalSampler",
    "collection_policy",
    "GaussianExplorationSampler",
    "noisy_collection_policy",
    # critics (critics.py) and networks (networks.py)
    "CRITIC_KINDS",
    "value_critic",
    "action_value_critic",
    "state_action_value_critic",
    "mlp",
    "karpathy_net",
    "atari_cnn",
    "nature_cnn",
    "split_output_layer",
    "orthogonal_init_",
    "ACTIVATIONS",
    "POLICY_GAIN",
    "VALUE_GAIN",
    "FlattenBatch",
    "ConcatInputs",
    # mixed precision (precision.py)
    "PRECISIONS",
    "Autocast",
    "autocast",
    "is_autocast",
    "resolve_precision",
]

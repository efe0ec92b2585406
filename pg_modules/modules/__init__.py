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
    BernoulliAction,
    CategoricalSampler,
    ClippedNormal,
    GaussianScale,
    OneHotCategoricalAction,
    bernoulli_actor,
    categorical_actor,
    collection_policy,
    gaussian_actor,
    head_output_features,
    tanh_normal_actor,
    unbatch_action_spec,
)
from pg_modules.modules.critics import CRITIC_KINDS, action_value_critic, state_action_value_critic, value_critic
from pg_modules.modules.deterministic import (
    NOISES,
    EpisodeStart,
    GaussianExplorationSampler,
    TanhBounds,
    action_half_range,
    deterministic_actor,
    exploration_noise,
    exploration_policy,
    noisy_collection_policy,
)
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

__all__ = [
    "HEADS",
    "DISCRETE_HEADS",
    "CONTINUOUS_HEADS",
    "SIGMA_MODES",
    "CRITIC_KINDS",
    "PRECISIONS",
    "BernoulliAction",
    "ClippedNormal",
    "OneHotCategoricalAction",
    "GaussianScale",
    "FlattenBatch",
    "ConcatInputs",
    "categorical_actor",
    "bernoulli_actor",
    "gaussian_actor",
    "tanh_normal_actor",
    "HEAD_BUILDERS",
    "head_output_features",
    "CategoricalSampler",
    "collection_policy",
    "NOISES",
    "TanhBounds",
    "EpisodeStart",
    "deterministic_actor",
    "action_half_range",
    "exploration_noise",
    "exploration_policy",
    "GaussianExplorationSampler",
    "noisy_collection_policy",
    "unbatch_action_spec",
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
    "Autocast",
    "autocast",
    "is_autocast",
    "resolve_precision",
]

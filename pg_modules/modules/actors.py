"""Stochastic policy heads as TorchRL :class:`~torchrl.modules.ProbabilisticActor` s.

Every head reads ``"observation"`` (or ``in_key``), runs a network producing the
distribution parameters, and samples ``"action"`` with its log-probability
(``"action_log_prob"``). Under ``set_exploration_type(ExplorationType.DETERMINISTIC)``
it returns the mode (the greedy action, or the mean for continuous heads).

Example:
    >>> import torch
    >>> from torch import nn
    >>> from tensordict import TensorDict
    >>> from torchrl.data import Categorical
    >>> actor = categorical_actor(nn.Linear(4, 2), Categorical(2))
    >>> actor(TensorDict({"observation": torch.zeros(3, 4)}, [3]))["action"].shape
    torch.Size([3])
"""

from __future__ import annotations

import torch
from tensordict.nn import InteractionType, NormalParamExtractor, TensorDictModule
from torch import distributions as D
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import IndependentNormal, ProbabilisticActor, TanhNormal

__all__ = [
    "HEADS",
    "DISCRETE_HEADS",
    "CONTINUOUS_HEADS",
    "SIGMA_MODES",
    "BernoulliAction",
    "GaussianScale",
    "categorical_actor",
    "bernoulli_actor",
    "gaussian_actor",
    "tanh_normal_actor",
    "head_output_features",
    "HEAD_BUILDERS",
]

DISCRETE_HEADS = ("categorical", "bernoulli")
CONTINUOUS_HEADS = ("gaussian", "tanh_normal")
HEADS = DISCRETE_HEADS + CONTINUOUS_HEADS
#: How a Gaussian head gets its standard deviation.
SIGMA_MODES = ("fixed", "learned", "state_dependent")


class BernoulliAction(D.Bernoulli):
    """One sigmoid picking between two actions: samples an integer index in {0, 1}.

    ``logits`` carry a trailing singleton (the network's single output); samples drop
    it so they match a ``Categorical(2)`` action spec of shape ``[*B]``. Index 1 is the
    action the sigmoid's probability refers to (UP in Karpathy's Pong).

    Example:
        >>> dist = BernoulliAction(logits=torch.zeros(3, 1))
        >>> dist.sample().dtype, dist.log_prob(torch.tensor([0, 1, 1])).shape
        (torch.int64, torch.Size([3]))
    """

    def __init__(self, logits: torch.Tensor, validate_args=None):
        super().__init__(logits=logits.squeeze(-1), validate_args=validate_args)

    def sample(self, sample_shape=torch.Size()):
        return super().sample(sample_shape).long()

    def log_prob(self, value):
        return super().log_prob(value.to(self.logits.dtype))

    @property
    def mode(self):
        return (self.logits > 0).long()

    @property
    def deterministic_sample(self):
        return self.mode


class GaussianScale(nn.Module):
    """Appends a state-independent standard deviation to a mean: ``loc -> (loc, scale)``.

    ``learned=True`` makes ``log(sigma)`` a parameter (one per action dimension);
    otherwise sigma stays fixed at ``init_sigma``.

    Example:
        >>> loc, scale = GaussianScale(2, init_sigma=0.5, learned=False)(torch.zeros(3, 2))
        >>> scale[0].tolist()
        [0.5, 0.5]
    """

    def __init__(self, action_dim: int, init_sigma: float = 1.0, learned: bool = True):
        super().__init__()
        log_sigma = torch.full((action_dim,), float(torch.tensor(init_sigma).log()))
        if learned:
            self.log_sigma = nn.Parameter(log_sigma)
        else:
            self.register_buffer("log_sigma", log_sigma)

    def forward(self, loc: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return loc, self.log_sigma.exp().expand_as(loc)


def _actor(module: nn.Module, param_keys, distribution_class, spec, in_key, distribution_kwargs=None):
    return ProbabilisticActor(
        TensorDictModule(module, in_keys=[in_key], out_keys=list(param_keys)),
        in_keys=list(param_keys),
        out_keys=["action"],
        spec=spec,
        distribution_class=distribution_class,
        distribution_kwargs=distribution_kwargs,
        return_log_prob=True,
        default_interaction_type=InteractionType.RANDOM,
    )


def categorical_actor(net: nn.Module, spec: TensorSpec, in_key="observation") -> ProbabilisticActor:
    """Softmax policy over ``n`` discrete actions; ``net`` outputs ``n`` logits.

    Example:
        >>> from torchrl.data import Categorical
        >>> actor = categorical_actor(nn.Linear(4, 3), Categorical(3))
    """
    return _actor(net, ["logits"], D.Categorical, spec, in_key)


def bernoulli_actor(net: nn.Module, spec: TensorSpec, in_key="observation") -> ProbabilisticActor:
    """Single-sigmoid policy for two actions (Karpathy's Pong UP/DOWN); ``net`` outputs 1 logit.

    Example:
        >>> from torchrl.data import Categorical
        >>> actor = bernoulli_actor(nn.Linear(4, 1), Categorical(2))
    """
    return _actor(net, ["logits"], BernoulliAction, spec, in_key)


def gaussian_actor(
    net: nn.Module,
    spec: TensorSpec,
    *,
    sigma: str = "learned",
    init_sigma: float = 1.0,
    in_key="observation",
) -> ProbabilisticActor:
    """Diagonal Gaussian policy for continuous actions.

    ``sigma``: ``"fixed"`` (constant ``init_sigma``), ``"learned"`` (a state-independent
    parameter), or ``"state_dependent"`` (``net`` outputs ``2 * action_dim`` values,
    split into mean and scale by :class:`~tensordict.nn.NormalParamExtractor`).
    Otherwise ``net`` outputs ``action_dim`` means.

    Example:
        >>> from torchrl.data import Bounded
        >>> actor = gaussian_actor(nn.Linear(3, 2), Bounded(-1, 1, (2,)), sigma="fixed")
    """
    if sigma not in SIGMA_MODES:
        raise ValueError(f"sigma must be one of {SIGMA_MODES}, got {sigma!r}")
    action_dim = spec.shape[-1]
    if sigma == "state_dependent":
        module = nn.Sequential(net, NormalParamExtractor())
    else:
        module = nn.Sequential(net, GaussianScale(action_dim, init_sigma, learned=sigma == "learned"))
    return _actor(module, ["loc", "scale"], IndependentNormal, spec, in_key)


def tanh_normal_actor(net: nn.Module, spec: TensorSpec, in_key="observation") -> ProbabilisticActor:
    """Tanh-squashed Gaussian, bounded by the action spec; ``net`` outputs ``2 * action_dim``.

    Example:
        >>> from torchrl.data import Bounded
        >>> actor = tanh_normal_actor(nn.Linear(3, 4), Bounded(-2, 2, (2,)))
    """
    kwargs = {"low": spec.space.low, "high": spec.space.high}
    return _actor(nn.Sequential(net, NormalParamExtractor()), ["loc", "scale"], TanhNormal, spec, in_key, kwargs)


def head_output_features(head: str, spec: TensorSpec, sigma: str = "learned") -> int:
    """Number of network outputs a head needs for an action spec.

    Example:
        >>> from torchrl.data import Categorical
        >>> head_output_features("bernoulli", Categorical(2))
        1
    """
    if head == "categorical":
        return int(spec.space.n)
    if head == "bernoulli":
        return 1
    action_dim = spec.shape[-1]
    if head == "tanh_normal" or (head == "gaussian" and sigma == "state_dependent"):
        return 2 * action_dim
    return action_dim


HEAD_BUILDERS = {
    "categorical": categorical_actor,
    "bernoulli": bernoulli_actor,
    "gaussian": gaussian_actor,
    "tanh_normal": tanh_normal_actor,
}

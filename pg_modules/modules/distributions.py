"""The action distributions of the stochastic heads, and the state-independent Gaussian scale.

Example:
    >>> import torch
    >>> dist = ClippedNormal(torch.zeros(2), torch.ones(2), low=torch.tensor(-0.5), high=torch.tensor(0.5))
    >>> dist.sample((100,)).abs().max().item()
    0.5
"""

from __future__ import annotations

import torch
from torch import distributions as D
from torch import nn
from torch.distributions import constraints
from torchrl.modules import OneHotCategorical

__all__ = ["BernoulliAction", "OneHotCategoricalAction", "ClippedNormal", "GaussianScale"]


class BernoulliAction(D.Bernoulli):
    """One sigmoid picking between two actions: samples an integer index in {0, 1}.

    Index 1 is the action the sigmoid's probability refers to (UP in Karpathy's Pong). Samples
    drop the logits' trailing singleton, so they match a ``Categorical(2)`` action spec of
    shape ``[*B]``.

    Args:
        logits (torch.Tensor): ``[*B, 1]``, the network's single output.
        one_hot (bool, optional): samples are one-hot ``[*B, 2]`` of ``dtype`` (a ``OneHot(2)``
            spec) and :meth:`log_prob` takes one-hot actions. Defaults to ``False``.
        dtype (torch.dtype, optional): dtype of one-hot samples. Defaults to ``torch.long``.

    Example:
        >>> dist = BernoulliAction(logits=torch.zeros(3, 1))
        >>> dist.sample().dtype, dist.log_prob(torch.tensor([0, 1, 1])).shape
        (torch.int64, torch.Size([3]))
        >>> BernoulliAction(logits=torch.full((1, 1), 5.0), one_hot=True).mode
        tensor([[0, 1]])
    """

    def __init__(self, logits: torch.Tensor, one_hot: bool = False, dtype: torch.dtype = torch.long, validate_args=None):
        super().__init__(logits=logits.squeeze(-1), validate_args=validate_args)
        self.one_hot = one_hot
        self.action_dtype = dtype

    def _encode(self, index: torch.Tensor) -> torch.Tensor:
        return nn.functional.one_hot(index, 2).to(self.action_dtype) if self.one_hot else index

    def sample(self, sample_shape=torch.Size()):
        return self._encode(super().sample(sample_shape).long())

    def log_prob(self, value):
        if self.one_hot:
            value = value[..., 1]
        return super().log_prob(value.to(self.logits.dtype))

    @property
    def mode(self):
        return self._encode((self.logits > 0).long())

    @property
    def deterministic_sample(self):
        return self.mode


class OneHotCategoricalAction(OneHotCategorical):
    """TorchRL's :class:`~torchrl.modules.OneHotCategorical` whose mode and samples are valid one-hot actions of ``dtype``.

    The mode is the one-hot of the first ``argmax`` (TorchRL's marks every maximal logit, so tied
    logits give ``[1, 1]``); :meth:`log_prob` takes one-hot actions of any dtype.

    Args:
        logits (torch.Tensor): ``[*B, n]``.
        dtype (torch.dtype, optional): dtype of samples and mode (a ``OneHot`` spec's: ``bool``
            unless set, ``GymEnv``'s ``int64``). Defaults to ``torch.long``.
        **kwargs: passed to :class:`~torchrl.modules.OneHotCategorical`.

    Example:
        >>> OneHotCategoricalAction(logits=torch.zeros(3)).mode
        tensor([1, 0, 0])
        >>> OneHotCategoricalAction(logits=torch.zeros(3), dtype=torch.bool).sample().dtype
        torch.bool
    """

    def __init__(self, logits: torch.Tensor, dtype: torch.dtype = torch.long, **kwargs):
        super().__init__(logits=logits, **kwargs)
        self.action_dtype = dtype

    def sample(self, sample_shape=torch.Size()):
        return super().sample(sample_shape).to(self.action_dtype)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        return super().log_prob(value.long())

    @property
    def mode(self) -> torch.Tensor:
        return nn.functional.one_hot(self.logits.argmax(-1), self.logits.shape[-1]).to(self.action_dtype)

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.mode


class ClippedNormal(D.Independent):
    """Diagonal Gaussian whose samples are clipped into ``[low, high]`` (a censored Gaussian).

    The law of ``clamp(X, low, high)`` for ``X ~ N(loc, scale)``: :meth:`log_prob` sums, per
    dimension, the Gaussian log-density inside the box and the log tail mass
    (``log Phi((low - loc) / scale)``, ``log Phi((loc - high) / scale)``) on a bound (Fujita &
    Maeda 2018, "Clipped Action Policy Gradient"). ``rsample`` has zero pathwise gradient where it
    clips; the mode is ``clamp(loc)``; :meth:`entropy` is the unclipped Gaussian's.

    Args:
        loc (torch.Tensor): the means ``[*B, d]``.
        scale (torch.Tensor): the standard deviations ``[*B, d]``.
        low (torch.Tensor): lower bounds, broadcast to ``loc``.
        high (torch.Tensor): upper bounds, broadcast to ``loc``.

    Example:
        >>> dist = ClippedNormal(torch.zeros(2), torch.ones(2), low=torch.tensor(-0.5), high=torch.tensor(0.5))
        >>> dist.sample((1000,)).abs().max().item()
        0.5
        >>> round(dist.log_prob(torch.tensor([0.5, 0.5])).exp().item(), 4)  # P(X >= 0.5) ** 2
        0.0952
    """

    arg_constraints = {"loc": constraints.real, "scale": constraints.positive}
    has_rsample = True

    def __init__(self, loc: torch.Tensor, scale: torch.Tensor, low: torch.Tensor, high: torch.Tensor, validate_args=None):
        super().__init__(D.Normal(loc, scale), 1, validate_args=validate_args)
        self.low = torch.as_tensor(low, dtype=loc.dtype, device=loc.device).expand_as(loc)
        self.high = torch.as_tensor(high, dtype=loc.dtype, device=loc.device).expand_as(loc)

    @property
    def loc(self) -> torch.Tensor:
        return self.base_dist.loc

    @property
    def scale(self) -> torch.Tensor:
        return self.base_dist.scale

    @constraints.dependent_property
    def support(self):
        return constraints.independent(constraints.interval(self.low, self.high), 1)

    def _clip(self, x: torch.Tensor) -> torch.Tensor:
        return torch.minimum(torch.maximum(x, self.low), self.high)

    def sample(self, sample_shape=torch.Size()):
        return self._clip(self.base_dist.sample(sample_shape))

    def rsample(self, sample_shape=torch.Size()):
        return self._clip(self.base_dist.rsample(sample_shape))

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        inside = self.base_dist.log_prob(value)
        below = torch.special.log_ndtr((self.low - self.loc) / self.scale)
        above = torch.special.log_ndtr((self.loc - self.high) / self.scale)
        log_prob = torch.where(value <= self.low, below, torch.where(value >= self.high, above, inside))
        return log_prob.sum(-1)

    @property
    def mode(self) -> torch.Tensor:
        return self._clip(self.loc)

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.mode

    @property
    def mean(self) -> torch.Tensor:
        alpha, beta = (self.low - self.loc) / self.scale, (self.high - self.loc) / self.scale
        cdf_a, cdf_b = torch.special.ndtr(alpha), torch.special.ndtr(beta)
        pdf_a, pdf_b = (torch.exp(-0.5 * z**2) / (2 * torch.pi) ** 0.5 for z in (alpha, beta))
        return self.low * cdf_a + self.high * (1 - cdf_b) + self.loc * (cdf_b - cdf_a) + self.scale * (pdf_a - pdf_b)

    @property
    def variance(self) -> torch.Tensor:
        raise NotImplementedError("ClippedNormal has no variance implemented")


class GaussianScale(nn.Module):
    """Appends a state-independent standard deviation to a mean: ``loc -> (loc, scale)``.

    Args:
        action_dim (int): number of action dimensions (one sigma each).
        init_sigma (float, optional): the initial standard deviation. Defaults to ``1.0``.
        learned (bool, optional): ``log(sigma)`` is a parameter; otherwise a buffer fixed at
            ``init_sigma``. Defaults to ``True``.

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

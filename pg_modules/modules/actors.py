"""Stochastic policy heads as TorchRL :class:`~torchrl.modules.ProbabilisticActor` s.

Every head reads ``"observation"`` (``in_key``), runs a network producing the
distribution parameters, and writes ``"action"`` (``action_key``) with its
log-probability (``log_prob_key``; by default TorchRL's own choice, ``"action_log_prob"``
for the action key ``"action"``, which is also the ``sample_log_prob`` key TorchRL's
losses read by default).

Exploration follows TorchRL's :class:`~torchrl.modules.ProbabilisticActor`: the
interaction type set by :func:`~torchrl.envs.set_exploration_type` decides, and outside
any such block the actor returns its deterministic action (the greedy action, the mean or
the clipped mean). TorchRL's collectors run the policy under
``ExplorationType.RANDOM``, so collected actions are sampled.

Every head builder takes ``params_key``: where the network writes the distribution's
parameters (``None``: at the root, ``"logits"`` or ``"loc"`` / ``"scale"``; a composite
actor of :mod:`pg_modules.app.builders.modules` nests each head's under ``("params", part)``).

Action specs may be one env's (``env.action_spec_unbatched``) or a batched env's
(``env.action_spec``): the leading dims beyond the action's own (none for ``Categorical``,
the last one for ``OneHot``, ``Bounded`` and ``Unbounded``) are batch dims, dropped.

Example:
    >>> import torch
    >>> from torch import nn
    >>> from tensordict import TensorDict
    >>> from torchrl.data import Categorical
    >>> from torchrl.envs import ExplorationType, set_exploration_type
    >>> actor = categorical_actor(nn.Linear(4, 2), Categorical(2))
    >>> with set_exploration_type(ExplorationType.RANDOM):
    ...     td = actor(TensorDict({"observation": torch.zeros(3, 4)}, [3]))
    >>> td["action"].shape, td["action_log_prob"].shape
    (torch.Size([3]), torch.Size([3]))
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict.nn import InteractionType, NormalParamExtractor, TensorDictModule, TensorDictModuleBase, interaction_type
from tensordict.utils import NestedKey, unravel_key
from torch import distributions as D
from torch import nn
from torch.distributions import constraints
from torchrl.data import Binary, Bounded, Categorical, MultiCategorical, MultiOneHot, OneHot, TensorSpec, Unbounded
from torchrl.modules import IndependentNormal, OneHotCategorical, ProbabilisticActor, TanhNormal

__all__ = [
    "HEADS",
    "DISCRETE_HEADS",
    "CONTINUOUS_HEADS",
    "SIGMA_MODES",
    "BernoulliAction",
    "OneHotCategoricalAction",
    "ClippedNormal",
    "GaussianScale",
    "categorical_actor",
    "bernoulli_actor",
    "gaussian_actor",
    "tanh_normal_actor",
    "head_output_features",
    "unbatch_action_spec",
    "HEAD_BUILDERS",
    "CategoricalSampler",
    "collection_policy",
]

DISCRETE_HEADS = ("categorical", "bernoulli")
CONTINUOUS_HEADS = ("gaussian", "tanh_normal")
HEADS = DISCRETE_HEADS + CONTINUOUS_HEADS
#: How a Gaussian head gets its standard deviation.
SIGMA_MODES = ("fixed", "learned", "state_dependent")


# ----------------------------------------------------------------------------- specs
def unbatch_action_spec(spec: TensorSpec) -> tuple[torch.Size, TensorSpec]:
    """``(batch_shape, one env's spec)`` of an action spec, batched (``env.action_spec``) or not.

    An action is a scalar index for ``Categorical``, a vector for ``OneHot``, ``Bounded``
    and ``Unbounded``; every dim before it is a batch dim. Raises ``ValueError`` for specs
    no head here can produce (multi-discrete, binary, integer boxes).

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


def _discrete_spec(spec: TensorSpec, head: str) -> tuple[TensorSpec, bool]:
    """One env's discrete spec and whether its actions are one-hot."""
    _, spec = unbatch_action_spec(spec)
    if not isinstance(spec, (Categorical, OneHot)):
        raise ValueError(f"head={head} needs a Categorical or OneHot action spec, got {type(spec).__name__}")
    return spec, isinstance(spec, OneHot)


def _continuous_spec(spec: TensorSpec, head: str) -> TensorSpec:
    _, spec = unbatch_action_spec(spec)
    if not isinstance(spec, (Bounded, Unbounded)):
        raise ValueError(f"head={head} needs a Bounded or Unbounded action spec, got {type(spec).__name__}")
    return spec


# ----------------------------------------------------------------------------- distributions
class BernoulliAction(D.Bernoulli):
    """One sigmoid picking between two actions: samples an integer index in {0, 1}.

    ``logits`` carry a trailing singleton (the network's single output); samples drop
    it so they match a ``Categorical(2)`` action spec of shape ``[*B]``. Index 1 is the
    action the sigmoid's probability refers to (UP in Karpathy's Pong). With
    ``one_hot=True`` samples are one-hot instead (``[*B, 2]`` of ``dtype``, for a
    ``OneHot(2)`` spec) and :meth:`log_prob` takes one-hot actions.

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
    """TorchRL's :class:`~torchrl.modules.OneHotCategorical` with valid one-hot actions of the spec's dtype.

    TorchRL's ``mode`` marks every maximal logit, so tied logits (a zero-initialised
    output layer) give ``[1, 1]``, not an action; here the mode is the one-hot of the
    first ``argmax``, as :class:`torch.distributions.Categorical`'s. Samples and the mode
    have ``dtype`` (a ``OneHot`` spec's is ``bool`` unless set, ``GymEnv``'s ``int64``);
    :meth:`log_prob` takes one-hot actions of any dtype.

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

    The distribution of ``clamp(X, low, high)`` for ``X ~ N(loc, scale)``: a density inside
    the box and a probability mass on each bound. :meth:`log_prob` scores exactly that, per
    dimension, summed: the Gaussian log-density for ``low < a < high``, ``log P(X <= low) =
    log Phi((low - loc) / scale)`` for ``a <= low`` and ``log P(X >= high)`` for ``a >= high``.
    So the log-probability stored when sampling is the one a loss recomputes from the stored
    (clipped) action, and its score is the policy gradient of the policy actually executed
    (Fujita & Maeda 2018, "Clipped Action Policy Gradient": unbiased, lower variance than
    scoring the unclipped sample). ``rsample`` has zero pathwise gradient where it clips.
    The deterministic action is ``clamp(loc)``; :meth:`entropy` is that of the unclipped
    Gaussian (the clipped law mixes densities and masses: no common entropy), which is what
    an entropy bonus on ``scale`` needs.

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


# ----------------------------------------------------------------------------- heads
def _actor(
    module, param_keys, distribution_class, spec, in_key, action_key, log_prob_key, distribution_kwargs=None, params_key=None
):
    # params_key nests the distribution's parameters (a composite actor's heads each have their own)
    stored = list(param_keys) if params_key is None else [unravel_key((params_key, key)) for key in param_keys]
    return ProbabilisticActor(
        TensorDictModule(module, in_keys=[in_key], out_keys=stored),
        in_keys=list(param_keys) if params_key is None else dict(zip(param_keys, stored, strict=True)),
        out_keys=[action_key],
        spec=spec,
        distribution_class=distribution_class,
        distribution_kwargs=distribution_kwargs,
        return_log_prob=True,
        log_prob_key=log_prob_key,
    )


def categorical_actor(
    net: nn.Module,
    spec: TensorSpec,
    in_key: NestedKey = "observation",
    *,
    action_key: NestedKey = "action",
    log_prob_key: NestedKey | None = None,
    params_key: NestedKey | None = None,
) -> ProbabilisticActor:
    """Softmax policy over ``n`` discrete actions; ``net`` outputs ``n`` logits.

    A ``Categorical`` spec gets integer indices (``[*B]``); a ``OneHot`` spec (TorchRL's
    ``GymEnv`` default) gets one-hot actions (``[*B, n]``, from
    :class:`OneHotCategoricalAction`), so the env steps with the sampled action.

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> actor = categorical_actor(nn.Linear(4, 3), OneHot(3))
        >>> actor(TensorDict({"observation": torch.zeros(4)}, []))["action"].shape
        torch.Size([3])
    """
    spec, one_hot = _discrete_spec(spec, "categorical")
    if one_hot:
        kwargs = {"dtype": spec.dtype}
        return _actor(net, ["logits"], OneHotCategoricalAction, spec, in_key, action_key, log_prob_key, kwargs, params_key)
    return _actor(net, ["logits"], D.Categorical, spec, in_key, action_key, log_prob_key, params_key=params_key)


def bernoulli_actor(
    net: nn.Module,
    spec: TensorSpec,
    in_key: NestedKey = "observation",
    *,
    action_key: NestedKey = "action",
    log_prob_key: NestedKey | None = None,
    params_key: NestedKey | None = None,
) -> ProbabilisticActor:
    """Single-sigmoid policy for two actions (Karpathy's Pong UP/DOWN); ``net`` outputs 1 logit.

    ``spec`` is ``Categorical(2)`` (index actions) or ``OneHot(2)`` (one-hot actions).

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> actor = bernoulli_actor(nn.Linear(4, 1), OneHot(2))
        >>> actor(TensorDict({"observation": torch.zeros(5, 4)}, [5]))["action"].sum(-1).tolist()
        [1, 1, 1, 1, 1]
    """
    spec, one_hot = _discrete_spec(spec, "bernoulli")
    if int(spec.space.n) != 2:
        raise ValueError(f"head=bernoulli chooses between two actions; this env has {int(spec.space.n)}")
    kwargs = {"one_hot": one_hot, "dtype": spec.dtype}
    return _actor(net, ["logits"], BernoulliAction, spec, in_key, action_key, log_prob_key, kwargs, params_key)


def gaussian_actor(
    net: nn.Module,
    spec: TensorSpec,
    *,
    sigma: str = "learned",
    init_sigma: float = 1.0,
    clip: bool = True,
    in_key: NestedKey = "observation",
    action_key: NestedKey = "action",
    log_prob_key: NestedKey | None = None,
    params_key: NestedKey | None = None,
) -> ProbabilisticActor:
    """Diagonal Gaussian policy for continuous actions.

    ``sigma``: ``"fixed"`` (constant ``init_sigma``), ``"learned"`` (a state-independent
    parameter), or ``"state_dependent"`` (``net`` outputs ``2 * action_dim`` values,
    split into mean and scale by :class:`~tensordict.nn.NormalParamExtractor`).
    Otherwise ``net`` outputs ``action_dim`` means.

    ``clip`` (default ``True``), for a ``Bounded`` spec: actions are clipped into the
    bounds, so none falls outside (a plain Gaussian puts about 5% of its samples beyond
    the bounds of e.g. Pendulum). The distribution is then :class:`ClippedNormal`, and the
    log-probability of an action on a bound is the log of the Gaussian's tail mass beyond
    it (the log-density elsewhere): the stored log-probability equals the one a loss
    recomputes for the stored action, and the gradient is that of the clipped policy the
    env sees. The deterministic action is the clipped mean. ``clip=False`` keeps the
    plain Gaussian (:class:`~torchrl.modules.IndependentNormal`): actions may leave the
    bounds, and the env must clip them itself. With an ``Unbounded`` spec there is
    nothing to clip.

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl.envs import ExplorationType, set_exploration_type
        >>> actor = gaussian_actor(nn.Linear(3, 2), Bounded(-1, 1, (2,)), sigma="fixed", init_sigma=5.0)
        >>> with set_exploration_type(ExplorationType.RANDOM):
        ...     td = actor(TensorDict({"observation": torch.zeros(1000, 3)}, [1000]))
        >>> td["action"].abs().max().item()
        1.0
    """
    if sigma not in SIGMA_MODES:
        raise ValueError(f"sigma must be one of {SIGMA_MODES}, got {sigma!r}")
    spec = _continuous_spec(spec, "gaussian")
    action_dim = spec.shape[-1]
    if sigma == "state_dependent":
        module = nn.Sequential(net, NormalParamExtractor())
    else:
        module = nn.Sequential(net, GaussianScale(action_dim, init_sigma, learned=sigma == "learned"))
    if clip and isinstance(spec, Bounded):
        bounds = {"low": spec.space.low, "high": spec.space.high}
        return _actor(module, ["loc", "scale"], ClippedNormal, spec, in_key, action_key, log_prob_key, bounds, params_key)
    return _actor(module, ["loc", "scale"], IndependentNormal, spec, in_key, action_key, log_prob_key, params_key=params_key)


def tanh_normal_actor(
    net: nn.Module,
    spec: TensorSpec,
    in_key: NestedKey = "observation",
    *,
    action_key: NestedKey = "action",
    log_prob_key: NestedKey | None = None,
    params_key: NestedKey | None = None,
) -> ProbabilisticActor:
    """Tanh-squashed Gaussian, bounded by the (``Bounded``) action spec; ``net`` outputs ``2 * action_dim``.

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> actor = tanh_normal_actor(nn.Linear(3, 4), Bounded(-2, 2, (2,)))
        >>> actor(TensorDict({"observation": torch.zeros(3)}, []))["action"].shape
        torch.Size([2])
    """
    spec = _continuous_spec(spec, "tanh_normal")
    if not isinstance(spec, Bounded):
        raise ValueError("head=tanh_normal squashes into the action bounds: it needs a Bounded action spec")
    kwargs = {"low": spec.space.low, "high": spec.space.high}
    module = nn.Sequential(net, NormalParamExtractor())
    return _actor(module, ["loc", "scale"], TanhNormal, spec, in_key, action_key, log_prob_key, kwargs, params_key)


def head_output_features(head: str, spec: TensorSpec, sigma: str = "learned") -> int:
    """Number of network outputs a head needs for an action spec (batched or not).

    Raises ``ValueError`` for an unknown head or a spec the head cannot act in.

    Example:
        >>> from torchrl.data import Categorical
        >>> head_output_features("bernoulli", Categorical(2))
        1
    """
    if head not in HEADS:
        raise ValueError(f"head.name must be one of {HEADS}, got {head!r}")
    if head in DISCRETE_HEADS:
        spec, _ = _discrete_spec(spec, head)
        return int(spec.space.n) if head == "categorical" else 1
    action_dim = _continuous_spec(spec, head).shape[-1]
    if head == "tanh_normal" or (head == "gaussian" and sigma == "state_dependent"):
        return 2 * action_dim
    return action_dim


HEAD_BUILDERS: dict[str, Callable[..., ProbabilisticActor]] = {
    "categorical": categorical_actor,
    "bernoulli": bernoulli_actor,
    "gaussian": gaussian_actor,
    "tanh_normal": tanh_normal_actor,
}


# ----------------------------------------------------------------------------- collection
class CategoricalSampler(TensorDictModuleBase):
    """A lean stand-in for a :func:`categorical_actor` (integer actions) in a collector.

    It holds the actor itself (so the parameters are the actor's, never a copy) and, under
    ``ExplorationType.RANDOM``, does what the actor's :class:`~torchrl.modules.ProbabilisticActor`
    does there, without building a ``torch.distributions.Categorical`` and going through
    tensordict's dispatch machinery: it writes the same three entries (``logits``, the
    action, its log-probability) computed as ``Categorical(logits=...)``'s ``sample`` and
    ``log_prob`` do (one ``torch.multinomial`` draw per row from the softmax, the normalised
    logit of the drawn action), with one fused ``log_softmax`` where the distribution
    subtracts a ``logsumexp`` (~-15 us per call). The same distribution: the
    log-probabilities are the actor's up to float rounding (the losses' categorical fast path,
    :meth:`~pg_modules.objectives.common.PolicyGradientLoss._policy`, computes them the same
    way, so PPO's first ratio is exactly 1), and from the same RNG state the draws are the
    actor's except where a uniform falls within a rounding error of a class boundary. In any
    other exploration mode (evaluation: the greedy action) it calls the actor. The losses
    keep using the actor.

    Measured on CartPole (8 envs, 64-64 MLP, 1 thread): ~160 -> ~45 us per policy call.

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Categorical
        >>> from torchrl.envs import ExplorationType, set_exploration_type
        >>> actor = categorical_actor(nn.Linear(4, 2), Categorical(2))
        >>> sampler = CategoricalSampler(actor)
        >>> with set_exploration_type(ExplorationType.RANDOM):
        ...     td = sampler(TensorDict({"observation": torch.zeros(3, 4)}, [3]))
        >>> sorted(td.keys())
        ['action', 'action_log_prob', 'logits', 'observation']
    """

    def __init__(self, actor: ProbabilisticActor):
        super().__init__()
        if not is_lean_categorical(actor):
            raise ValueError("CategoricalSampler needs a categorical_actor with a Categorical (integer) action spec")
        self.actor = actor
        params, probabilistic = actor.module[0], actor.module[1]
        self.net = params.module
        self.in_key = params.in_keys[0]
        self.logits_key = params.out_keys[0]
        self.action_key = probabilistic.dist_sample_keys[0]
        self.log_prob_key = probabilistic.log_prob_key
        self.default_interaction_type = probabilistic.default_interaction_type
        self.in_keys = list(actor.in_keys)
        self.out_keys = list(actor.out_keys)

    def forward(self, tensordict):
        if (interaction_type() or self.default_interaction_type) is not InteractionType.RANDOM:
            return self.actor(tensordict)
        logits = self.net(tensordict.get(self.in_key))
        # torch.distributions.Categorical(logits=logits)'s .logits (normalised), .probs, .sample()
        # and .log_prob(), with log_softmax for its logits - logsumexp (equal up to rounding)
        normalized = nn.functional.log_softmax(logits, dim=-1)
        action = torch.multinomial(normalized.exp().reshape(-1, logits.shape[-1]), 1, True).view(logits.shape[:-1])
        log_prob = normalized.gather(-1, action.unsqueeze(-1)).squeeze(-1)
        tensordict.set(self.logits_key, logits)
        tensordict.set(self.action_key, action)
        tensordict.set(self.log_prob_key, log_prob)
        return tensordict


def is_lean_categorical(actor) -> bool:
    """Whether ``actor`` is a :func:`categorical_actor` over integer actions that
    :class:`CategoricalSampler` reproduces exactly (one net, ``torch.distributions.Categorical``,
    log-probabilities returned, no per-module generator, one sample per call)."""
    if not isinstance(actor, ProbabilisticActor) or len(actor.module) != 2:
        return False
    params, probabilistic = actor.module[0], actor.module[1]
    return (
        type(params) is TensorDictModule
        and getattr(params, "_kwargs", None) is None
        and not (params._forward_hooks or params._forward_pre_hooks or actor._forward_hooks or actor._forward_pre_hooks)
        and len(params.in_keys) == 1
        and list(params.out_keys) == ["logits"]
        and list(probabilistic.in_keys) == ["logits"]
        and probabilistic.distribution_class is D.Categorical
        and not probabilistic.distribution_kwargs
        and probabilistic.return_log_prob
        and probabilistic.num_samples is None
        and len(probabilistic.dist_sample_keys) == 1
        and getattr(probabilistic, "_generator", None) is None
        and getattr(probabilistic, "_generator_key", None) is None
    )


def collection_policy(actor):
    """The policy a collector should run for ``actor``: a :class:`CategoricalSampler` over it
    when it reproduces the actor exactly (see :func:`is_lean_categorical`), else the actor."""
    return CategoricalSampler(actor) if is_lean_categorical(actor) else actor

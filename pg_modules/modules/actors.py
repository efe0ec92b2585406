"""Stochastic policy heads as TorchRL :class:`~torchrl.modules.ProbabilisticActor` s.

Every head reads ``in_key`` (default ``"observation"``), runs a network producing the
distribution's parameters, and writes ``action_key`` (default ``"action"``) with its
log-probability at ``log_prob_key`` (default: TorchRL's, ``"action_log_prob"`` for the action key
``"action"``); ``params_key`` nests the distribution's parameters (default: at the root,
``"logits"`` or ``"loc"`` / ``"scale"``). Outside a :func:`~torchrl.envs.set_exploration_type`
block the actor returns its deterministic action (greedy, mean, or clipped mean); TorchRL's
collectors sample (``ExplorationType.RANDOM``). Action specs may be one env's or a batched env's
(:func:`~pg_modules.modules.specs.unbatch_action_spec`).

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
from typing import TYPE_CHECKING, TypedDict

from tensordict.nn import NormalParamExtractor, TensorDictModule
from tensordict.utils import NestedKey, unravel_key
from torch import distributions as D
from torch import nn
from torchrl.data import Bounded, TensorSpec
from torchrl.modules import IndependentNormal, ProbabilisticActor, TanhNormal

from pg_modules.modules.distributions import BernoulliAction, ClippedNormal, GaussianScale, OneHotCategoricalAction
from pg_modules.modules.specs import continuous_action_spec, discrete_action_spec

if TYPE_CHECKING:
    from typing_extensions import Unpack

__all__ = [
    "HEADS",
    "DISCRETE_HEADS",
    "CONTINUOUS_HEADS",
    "SIGMA_MODES",
    "HeadKeys",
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


class HeadKeys(TypedDict, total=False):
    """The keys every head builder takes besides ``in_key`` (module docstring).

    Example:
        >>> from torch import nn
        >>> from torchrl.data import Categorical
        >>> keys = HeadKeys(action_key="move", log_prob_key="move_log_prob")
        >>> categorical_actor(nn.Linear(4, 2), Categorical(2), **keys).out_keys
        ['logits', 'move', 'move_log_prob']
    """

    action_key: NestedKey
    log_prob_key: NestedKey | None
    params_key: NestedKey | None


def _actor(
    module,
    param_keys,
    distribution_class,
    spec,
    in_key,
    distribution_kwargs=None,
    *,
    action_key: NestedKey = "action",
    log_prob_key: NestedKey | None = None,
    params_key: NestedKey | None = None,
) -> ProbabilisticActor:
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
    net: nn.Module, spec: TensorSpec, in_key: NestedKey = "observation", **keys: Unpack[HeadKeys]
) -> ProbabilisticActor:
    """Softmax policy over ``n`` discrete actions; ``net`` outputs ``n`` logits.

    Args:
        net (nn.Module): the network, ``n`` outputs.
        spec (TensorSpec): ``Categorical`` (integer actions ``[*B]``) or ``OneHot`` (one-hot
            actions ``[*B, n]`` from :class:`~pg_modules.modules.distributions.OneHotCategoricalAction`).
        in_key (NestedKey, optional): the observation key. Defaults to ``"observation"``.
        **keys: ``action_key``, ``log_prob_key``, ``params_key`` (:class:`HeadKeys`).

    Returns:
        A :class:`~torchrl.modules.ProbabilisticActor` sampling from ``torch.distributions.Categorical``
        (integer actions) or from ``OneHotCategoricalAction`` (one-hot actions), log-probabilities returned.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> actor = categorical_actor(nn.Linear(4, 3), OneHot(3))
        >>> actor(TensorDict({"observation": torch.zeros(4)}, []))["action"].shape
        torch.Size([3])
    """
    spec, one_hot = discrete_action_spec(spec, "categorical")
    if one_hot:
        kwargs = {"dtype": spec.dtype}
        return _actor(net, ["logits"], OneHotCategoricalAction, spec, in_key, kwargs, **keys)
    return _actor(net, ["logits"], D.Categorical, spec, in_key, **keys)


def bernoulli_actor(
    net: nn.Module, spec: TensorSpec, in_key: NestedKey = "observation", **keys: Unpack[HeadKeys]
) -> ProbabilisticActor:
    """Single-sigmoid policy for two actions (Karpathy's Pong UP/DOWN); ``net`` outputs 1 logit.

    Args:
        net (nn.Module): the network, one output.
        spec (TensorSpec): ``Categorical(2)`` (index actions) or ``OneHot(2)`` (one-hot actions).
        in_key (NestedKey, optional): the observation key. Defaults to ``"observation"``.
        **keys: ``action_key``, ``log_prob_key``, ``params_key`` (:class:`HeadKeys`).

    Returns:
        The actor: :class:`~pg_modules.modules.distributions.BernoulliAction` samples, and their log-probabilities.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> actor = bernoulli_actor(nn.Linear(4, 1), OneHot(2))
        >>> actor(TensorDict({"observation": torch.zeros(5, 4)}, [5]))["action"].sum(-1).tolist()
        [1, 1, 1, 1, 1]
    """
    spec, one_hot = discrete_action_spec(spec, "bernoulli")
    if int(spec.space.n) != 2:
        raise ValueError(f"head=bernoulli chooses between two actions; this env has {int(spec.space.n)}")
    kwargs = {"one_hot": one_hot, "dtype": spec.dtype}
    return _actor(net, ["logits"], BernoulliAction, spec, in_key, kwargs, **keys)


def gaussian_actor(
    net: nn.Module,
    spec: TensorSpec,
    *,
    sigma: str = "learned",
    init_sigma: float = 1.0,
    clip: bool = True,
    in_key: NestedKey = "observation",
    **keys: Unpack[HeadKeys],
) -> ProbabilisticActor:
    """Diagonal Gaussian policy for continuous actions.

    Args:
        net (nn.Module): the network: ``action_dim`` means, or ``2 * action_dim`` values (mean and
            scale, split by :class:`~tensordict.nn.NormalParamExtractor`) for ``sigma="state_dependent"``.
        spec (TensorSpec): a ``Bounded`` or ``Unbounded`` action spec.
        sigma (str, optional): ``"fixed"`` (constant ``init_sigma``), ``"learned"`` (a
            state-independent parameter) or ``"state_dependent"``. Defaults to ``"learned"``.
        init_sigma (float, optional): the initial standard deviation. Defaults to ``1.0``.
        clip (bool, optional): for a ``Bounded`` spec, actions are clipped into the bounds and the
            distribution is :class:`~pg_modules.modules.distributions.ClippedNormal` (its
            log-probability on a bound is the log tail mass; the deterministic action is the clipped
            mean). ``False``: :class:`~torchrl.modules.IndependentNormal`, actions may leave the
            bounds. Defaults to ``True``.
        in_key (NestedKey, optional): the observation key. Defaults to ``"observation"``.
        **keys: ``action_key``, ``log_prob_key``, ``params_key`` (:class:`HeadKeys`).

    Returns:
        A TorchRL actor (``ClippedNormal`` with ``clip`` on a ``Bounded`` spec, else ``IndependentNormal``),
        log-probabilities returned.

    Example:
        >>> import torch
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
    spec = continuous_action_spec(spec, "gaussian")
    action_dim = spec.shape[-1]
    if sigma == "state_dependent":
        module = nn.Sequential(net, NormalParamExtractor())
    else:
        module = nn.Sequential(net, GaussianScale(action_dim, init_sigma, learned=sigma == "learned"))
    if clip and isinstance(spec, Bounded):
        bounds = {"low": spec.space.low, "high": spec.space.high}
        return _actor(module, ["loc", "scale"], ClippedNormal, spec, in_key, bounds, **keys)
    return _actor(module, ["loc", "scale"], IndependentNormal, spec, in_key, **keys)


def tanh_normal_actor(
    net: nn.Module, spec: TensorSpec, in_key: NestedKey = "observation", **keys: Unpack[HeadKeys]
) -> ProbabilisticActor:
    """Tanh-squashed Gaussian, bounded by the (``Bounded``) action spec; ``net`` outputs ``2 * action_dim``.

    Args:
        net (nn.Module): the network, ``2 * action_dim`` outputs (mean and scale).
        spec (TensorSpec): a ``Bounded`` action spec.
        in_key (NestedKey, optional): the observation key. Defaults to ``"observation"``.
        **keys: ``action_key``, ``log_prob_key``, ``params_key`` (:class:`HeadKeys`).

    Returns:
        A probabilistic actor over :class:`~torchrl.modules.TanhNormal`; it returns log-probabilities too.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> actor = tanh_normal_actor(nn.Linear(3, 4), Bounded(-2, 2, (2,)))
        >>> actor(TensorDict({"observation": torch.zeros(3)}, []))["action"].shape
        torch.Size([2])
    """
    spec = continuous_action_spec(spec, "tanh_normal")
    if not isinstance(spec, Bounded):
        raise ValueError("head=tanh_normal squashes into the action bounds: it needs a Bounded action spec")
    kwargs = {"low": spec.space.low, "high": spec.space.high}
    module = nn.Sequential(net, NormalParamExtractor())
    return _actor(module, ["loc", "scale"], TanhNormal, spec, in_key, kwargs, **keys)


def head_output_features(head: str, spec: TensorSpec, sigma: str = "learned") -> int:
    """Number of network outputs a head needs for an action spec (batched or not).

    Args:
        head (str): one of :data:`HEADS`.
        spec (TensorSpec): one env's or a batched env's action spec.
        sigma (str, optional): the Gaussian head's ``sigma`` mode. Defaults to ``"learned"``.

    Returns:
        The number of outputs; ``ValueError`` for an unknown head or a spec the head cannot act in.

    Example:
        >>> from torchrl.data import Categorical
        >>> head_output_features("bernoulli", Categorical(2))
        1
    """
    if head not in HEADS:
        raise ValueError(f"head.name must be one of {HEADS}, got {head!r}")
    if head in DISCRETE_HEADS:
        spec, _ = discrete_action_spec(spec, head)
        return int(spec.space.n) if head == "categorical" else 1
    action_dim = continuous_action_spec(spec, head).shape[-1]
    if head == "tanh_normal" or (head == "gaussian" and sigma == "state_dependent"):
        return 2 * action_dim
    return action_dim


HEAD_BUILDERS: dict[str, Callable[..., ProbabilisticActor]] = {
    "categorical": categorical_actor,
    "bernoulli": bernoulli_actor,
    "gaussian": gaussian_actor,
    "tanh_normal": tanh_normal_actor,
}

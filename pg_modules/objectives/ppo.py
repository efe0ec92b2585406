"""PPO (Schulman et al. 2017): drop-ins for TorchRL's PPOLoss and ClipPPOLoss."""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import cast

import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torchrl.modules.value_norm import ValueNorm
from torchrl.objectives.utils import ValueEstimators

from pg_modules.objectives.base import (
    LOSS_NAMES,
    PolicyGradientKeys,
    PolicyGradientLoss,
    check_entropy_coeff,
    key_list,
    sum_heads,
)

__all__ = ["PPOLoss", "ClipPPOLoss"]


def _explained_variance(target: torch.Tensor, prediction: torch.Tensor) -> torch.Tensor:
    """``1 - Var[target - prediction] / Var[target]`` over the first batch dim; ``nan`` where
    the targets' variance is zero up to their rounding (a single row, constant targets), as
    SB3 and CleanRL report it, where dividing by ``eps`` gives ``1.0`` or ``-1e7``.

    Example:
        >>> _explained_variance(torch.tensor([[1.0], [3.0]]), torch.tensor([[1.0], [3.0]]))
        tensor([1.])
        >>> _explained_variance(torch.tensor([[1.0]]), torch.tensor([[0.0]]))
        tensor([nan])
    """
    total = torch.var(target, correction=0, dim=0)
    residual = torch.var(target - prediction, correction=0, dim=0)
    eps = torch.finfo(total.dtype).eps
    explained = 1.0 - residual / (total + eps)  # TorchRL's numbers where the variance is not 0
    return torch.where(total > eps * target.pow(2).mean(0), explained, torch.full_like(total, float("nan")))


def _effective_sample_size(log_weight: torch.Tensor) -> torch.Tensor:
    """Effective sample size of the importance weights over the first batch dim, divided by its size.

    Example:
        >>> _effective_sample_size(torch.zeros(4, 1))
        tensor(1.)
    """
    lw = log_weight.squeeze(-1)
    return (2 * lw.logsumexp(0) - (2 * lw).logsumexp(0)).exp() / log_weight.shape[0]


class PPOLoss(PolicyGradientLoss):
    """Unclipped PPO surrogate ``-(pi(a|s) / pi_old(a|s)) * A``: :class:`torchrl.objectives.PPOLoss`'s
    arguments, defaults, keys and outputs; the base of :class:`ClipPPOLoss`.

    ``pi_old`` is read from ``sample_log_prob`` (the behaviour policy's log-probability
    the collector stored). The advantage is the input's when there is one (an epoch loop
    computes it once per batch), else the value estimator's (TorchRL's default, GAE with
    ``gamma=0.99, lmbda=0.95``); the input tensordict is not modified. Outputs:
    ``loss_objective``, ``kl_approx`` (mean ``log pi_old - log pi``), ``entropy`` and
    ``loss_entropy`` (``entropy_bonus``), ``loss_critic`` and ``explained_variance``
    (``log_explained_variance``), ``value_clip_fraction`` (``clip_value``).

    Args:
        actor_network: a probabilistic actor.
        critic_network: a ``V(s)`` operator; may be ``None`` when ``critic_coeff`` is
            ``None`` or ``0`` (the advantage must then be in the input).

    Keyword Args:
        entropy_bonus, samples_mc_entropy, entropy_coeff (``0.01``): as :class:`~pg_modules.objectives.A2CLoss`.
        log_explained_variance: write ``explained_variance`` of the critic. Default ``True``.
        critic_coeff: ``None`` (default) means ``1.0`` with a critic; ``0``/``None``
            without one drop the critic loss.
        normalize_advantage: standardise the advantage over the batch (over the valid
            steps when the estimator wrote ``"shifted_valid"``), excluding
            ``normalize_advantage_exclude_dims`` from the statistics.
        advantage_norm: a :class:`~torchrl.modules.ValueNorm` rescaling the advantage;
            exclusive with ``normalize_advantage``.
        separate_losses: the critic loss sees a detached input and detached shared
            parameters, so shared layers learn from the policy loss only.
        clip_value: a float (see ClipPPOLoss for ``True``).
        delay_actor: keep a detached copy of the actor (``target_actor_network_params``)
            as the proximal policy (PPO-EWMA); the surrogate stays weighted by the
            behaviour ratio. Needs ``functional``.
        max_importance_ratio: cap of the behaviour ratio (the behaviour log-probability
            is lifted, so capped samples keep a rescaled gradient).
        device: device of the buffers.
        others: as in TorchRL, see :class:`~pg_modules.objectives.base.PolicyGradientLoss`.

    Example (an advantage computed once per batch, as in an epoch loop):
        >>> import torch
        >>> from torch import nn
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from pg_modules.modules import tanh_normal_actor, value_critic
        >>> actor = tanh_normal_actor(nn.Linear(4, 4), Bounded(-1.0, 1.0, (2,)))
        >>> loss = PPOLoss(actor, value_critic(nn.Linear(4, 1)))
        >>> data = TensorDict(observation=torch.randn(6, 4), action=torch.rand(6, 2) - 0.5,
        ...                   action_log_prob=torch.zeros(6), advantage=torch.randn(6, 1),
        ...                   value_target=torch.randn(6, 1), batch_size=[6])
        >>> sorted(loss(data).keys())
        ['entropy', 'explained_variance', 'kl_approx', 'loss_critic', 'loss_entropy', 'loss_objective']
    """

    _AcceptedKeys = PolicyGradientKeys
    default_keys = _AcceptedKeys
    tensor_keys: PolicyGradientKeys
    default_value_estimator = ValueEstimators.GAE
    loss_names = LOSS_NAMES["PPOLoss"]
    _schedulable_buffers = frozenset({"entropy_coeff", "critic_coeff", "clip_value", "max_importance_ratio"})
    _message_name = "PPO"
    reports_head_entropy = True

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential | None = None,
        critic_network: TensorDictModule | None = None,
        *,
        entropy_bonus: bool = True,
        samples_mc_entropy: int = 1,
        entropy_coeff: float | Mapping[NestedKey, float] | None = None,
        log_explained_variance: bool = True,
        critic_coeff: float | None = None,
        loss_critic_type: str = "smooth_l1",
        normalize_advantage: bool = False,
        normalize_advantage_exclude_dims: tuple[int, ...] = (),
        advantage_norm: ValueNorm | None = None,
        gamma: float | None = None,
        separate_losses: bool = False,
        advantage_key: str | None = None,
        value_target_key: str | None = None,
        value_key: str | None = None,
        functional: bool = True,
        actor: ProbabilisticTensorDictSequential | None = None,
        critic: TensorDictModule | None = None,
        reduction: str | None = None,
        clip_value: float | None = None,
        delay_actor: bool = False,
        max_importance_ratio: float | None = None,
        device: torch.device | None = None,
        **kwargs,
    ):
        actor_network, critic_network = self._resolve_networks(actor_network, critic_network, actor, critic, kwargs)
        if critic_network is not None:  # TorchRL's rule: None means 1.0, 0 means no critic loss
            critic_coeff = 1.0 if critic_coeff is None else (None if critic_coeff == 0 else critic_coeff)
        if actor_network is None or (critic_network is None and critic_coeff not in (None, 0.0)):
            raise TypeError("Missing positional arguments actor_network or critic_network.")
        if delay_actor and not functional:
            raise ValueError(
                "delay_actor=True requires functional=True: the proximal policy is held in "
                "target_actor_network_params, which only exists for functionalized modules."
            )
        if advantage_norm is not None and normalize_advantage:
            raise ValueError(
                "normalize_advantage=True and advantage_norm are mutually exclusive: pass either the mean/std "
                "standardization flag or a ValueNorm instance, not both."
            )
        if max_importance_ratio is not None and max_importance_ratio <= 0:
            raise ValueError(f"max_importance_ratio must be > 0, got {max_importance_ratio}.")
        entropy_coeff, entropy_coeff_map = check_entropy_coeff(entropy_coeff)
        super().__init__(
            actor_network,
            critic_network,
            functional=functional,
            reduction=reduction,
            loss_critic_type=loss_critic_type,
            separate_losses=separate_losses,
            delay_actor=delay_actor,
        )
        self._refuse_deprecated_arguments(gamma, advantage=advantage_key, value_target=value_target_key, value=value_key)
        self._entropy_coeff_map = entropy_coeff_map
        self.delay_actor = delay_actor
        self.log_explained_variance = log_explained_variance
        self.samples_mc_entropy = samples_mc_entropy
        self.entropy_bonus = entropy_bonus
        self.normalize_advantage = normalize_advantage
        self.normalize_advantage_exclude_dims = normalize_advantage_exclude_dims
        self.advantage_norm = advantage_norm
        if device is None:
            device = next(iter(self.parameters()), torch.empty(0)).device
        self._buffer_device = device
        for name, value in (
            ("entropy_coeff", entropy_coeff),
            ("critic_coeff", critic_coeff),
            ("clip_value", clip_value),
            ("max_importance_ratio", max_importance_ratio),
        ):
            self.register_coeff_buffer(name, value, device=device)
        self._has_critic = bool(self.critic_coeff is not None and self.critic_coeff > 0)
        self._keys_from_actor()

    @property
    def _sample_log_prob_key(self) -> NestedKey | list[NestedKey]:
        """The behaviour log-probability's key, or one key per head of a composite action
        (never ``None``: :class:`~pg_modules.objectives.base.SampleLogProbDefault` sets it)."""
        return cast(NestedKey | list, self.tensor_keys.sample_log_prob)

    def _extra_in_keys(self) -> list:
        return [*super()._extra_in_keys(), *key_list(self._sample_log_prob_key)]

    def _default_out_keys(self) -> list:
        keys = [self.loss_names["actor"], *self._objective_stats()]
        if self.entropy_bonus:
            keys += self._entropy_out_keys()
        if self._has_critic:
            keys.append(self.loss_names["critic"])
            if self.clip_value:
                keys.append("value_clip_fraction")
        return keys + self._ratio_stats()

    def _objective_stats(self) -> list:
        """Metrics listed right after ``loss_objective`` in ``out_keys`` (TorchRL's order)."""
        return []

    def _ratio_stats(self) -> list:
        """Metrics listed last in ``out_keys`` (TorchRL lists none for PPOLoss, though it writes ``kl_approx``)."""
        return []

    # -------------------------------------------------------------- advantage
    def _standardize_advantage(self, advantage: torch.Tensor, tensordict: TensorDictBase) -> torch.Tensor:
        """``(A - mean) / std`` over every dim but ``normalize_advantage_exclude_dims``; over
        the valid steps only (biased std, floor ``1e-4``) when ``"shifted_valid"`` is there."""
        excluded = {d % advantage.ndim for d in self.normalize_advantage_exclude_dims}
        dims = [d for d in range(advantage.ndim) if d not in excluded]
        if not dims:
            warnings.warn("advantage normalization excludes every dim: the advantage is left as it is", stacklevel=2)
            return advantage
        mask = tensordict.get("shifted_valid", None)
        if mask is None:
            mean, std = advantage.mean(dims, keepdim=True), advantage.std(dims, keepdim=True)
            return (advantage - mean) / std.clamp_min(torch.finfo(torch.float).resolution)
        while mask.ndim < advantage.ndim:
            mask = mask.unsqueeze(-1)
        mask = mask.expand_as(advantage).to(advantage.dtype)
        count = mask.sum(dims, keepdim=True).clamp_min(1)
        mean = (advantage * mask).sum(dims, keepdim=True) / count
        std = (((advantage - mean) ** 2 * mask).sum(dims, keepdim=True) / count).sqrt().clamp_min(1e-4)
        return (advantage - mean) / std

    def _normalized_advantage(self, tensordict: TensorDictBase) -> torch.Tensor:
        if self._critic is None and tensordict.get(self.tensor_keys.advantage, None) is None:
            raise RuntimeError("Critic network is not specified, cannot compute advantage within forward.")
        advantage = self._advantage(tensordict)
        if self.normalize_advantage and advantage.numel() > 1:
            if advantage.numel() > tensordict.batch_size.numel() and not len(self.normalize_advantage_exclude_dims):
                warnings.warn(
                    "You requested advantage normalization and the advantage key has more dimensions than the "
                    "tensordict batch. Make sure to pass `normalize_advantage_exclude_dims` if you want to keep "
                    "any dimension independent while computing normalization statistics.",
                    stacklevel=2,
                )
            advantage = self._standardize_advantage(advantage, tensordict)
        return advantage

    # ------------------------------------------------------------------ ratio
    def _prev_log_prob(self, tensordict: TensorDictBase) -> torch.Tensor | TensorDictBase:
        """``log pi_old(a|s)``, the behaviour policy's stored log-probability (one per head of a composite action)."""
        key = self._sample_log_prob_key
        if isinstance(key, (str, tuple)):
            prev_log_prob = tensordict.get(key, None)
        else:  # a composite action's per-head log-probabilities
            prev_log_prob = tensordict.select(*key_list(key), strict=False)
            prev_log_prob = None if prev_log_prob.is_empty() else prev_log_prob
        if prev_log_prob is None:
            raise KeyError(f"Couldn't find the log-prob {key} in the input data.")
        if prev_log_prob.requires_grad:
            raise RuntimeError(f"tensordict stored {key} requires grad.")
        return prev_log_prob

    def _log_weight(self, tensordict: TensorDictBase, advantage: torch.Tensor):
        """The log importance weight of the stored actions under the current policy.

        Args:
            tensordict: the batch, with the behaviour log-probability ``sample_log_prob``.
            advantage: the advantage the weight multiplies; a composite action's heads are summed down to
                its batch shape, and a weight that would broadcast against it to an outer product raises.

        Returns:
            ``(log_weight, dist, kl_approx, log_is_weight, trunk_output)``: ``log(pi / pi_prox)``, the
            policy, ``log(pi_prox / pi)``, the gradient-free correction ``log(pi_prox / pi_old)`` (``None``
            when the proximal policy is the behaviour policy and no ratio cap is set) and the shared
            trunk's output for the critic (:meth:`_log_prob_and_trunk`). ``pi_prox`` is ``pi_old``
            unless ``delay_actor``.
        """
        prev_log_prob = self._prev_log_prob(tensordict)
        log_prob, dist, trunk_output = self._log_prob_and_trunk(tensordict, need_dist=bool(self.entropy_bonus))
        prox_log_prob = prev_log_prob
        if self.delay_actor:
            with torch.no_grad():
                prox_log_prob, _ = self._policy(tensordict, params=self.target_actor_network_params, need_dist=False)
        if is_tensor_collection(log_prob) and not is_tensor_collection(prev_log_prob) and len(log_prob.keys(True, True)) > 1:
            # one tensor for several heads: an aggregate, which the per-head sums below must match
            warnings.warn(
                "You are using a composite distribution, yet your log-probability is a tensor. Make sure you have "
                "called tensordict.nn.set_composite_lp_aggregate(False).set() at the beginning of your script to "
                "get a proper composite log-prob.",
                UserWarning,
                stacklevel=3,
            )
        # per head, then summed over the heads: the joint ratio of a composite action
        batch_shape = advantage.shape[:-1]
        log_prob, prox_log_prob, prev_log_prob = (sum_heads(lp, batch_shape) for lp in (log_prob, prox_log_prob, prev_log_prob))
        log_weight = (log_prob - prox_log_prob).unsqueeze(-1)
        self._check_broadcast(advantage, log_weight)
        kl_approx = (prox_log_prob - log_prob).unsqueeze(-1)
        log_is_weight = (prox_log_prob - prev_log_prob).unsqueeze(-1) if self.delay_actor else None
        if self.max_importance_ratio is not None:
            lifted = self.max_importance_ratio.log() - log_weight.detach()
            log_is_weight = torch.minimum(torch.zeros_like(log_weight) if log_is_weight is None else log_is_weight, lifted)
        return log_weight, dist, kl_approx, log_is_weight, trunk_output

    @staticmethod
    def _check_broadcast(advantage: torch.Tensor, log_weight: torch.Tensor) -> None:
        try:
            shape = torch.broadcast_shapes(advantage.shape, log_weight.shape)
        except RuntimeError:  # incompatible shapes fail downstream with a shape error
            return
        if shape.numel() > max(advantage.numel(), log_weight.numel()):
            raise ValueError(
                f"The advantage (shape={tuple(advantage.shape)}) and the log-weight (shape={tuple(log_weight.shape)}) "
                f"would broadcast to {tuple(shape)}, an outer product over samples: give the advantage its "
                "trailing value dimension (advantage.unsqueeze(-1))."
            )

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = tensordict.copy()
        advantage = self._normalized_advantage(tensordict)
        log_weight, dist, kl_approx, log_is_weight, trunk_output = self._log_weight(tensordict, advantage)
        # unclipped: the behaviour ratio pi / pi_old times the advantage
        log_behav_weight = log_weight if log_is_weight is None else log_weight + log_is_weight
        gain = log_behav_weight.exp() * advantage
        out = TensorDict({"loss_objective": -gain, "kl_approx": kl_approx.detach().mean()}, batch_size=[])
        if self.entropy_bonus:
            self._add_entropy(out, dist, advantage.shape[:-1])
        if self._has_critic:
            self._add_critic_loss(out, tensordict, trunk_output)
        return self._reduce_losses(out, tensordict)

    def loss_critic(self, tensordict: TensorDictBase, trunk_output: torch.Tensor | None = None):
        """The critic loss (TorchRL's method): the critic reads the whole tensordict, detached with ``separate_losses``.

        Args:
            tensordict: the batch, with ``value_target`` (and ``state_value`` for ``clip_value``).
            trunk_output: the shared trunk's output, if the actor just computed it.

        Returns:
            ``(critic loss, clip fraction, explained variance)``, unreduced; ``None`` for the ones not asked for.
        """
        if self.separate_losses:
            tensordict = tensordict.detach()
        old_value = self._old_value(tensordict)  # before the critic writes its own value over it
        value = self._critic_value(tensordict, isolated=False, trunk_output=trunk_output)
        loss, clip_fraction, target = self._value_loss(tensordict, value, old_value)
        explained_variance = None
        if self.log_explained_variance:
            with torch.no_grad():
                if is_tensor_collection(target):  # a composite value: one per entry
                    explained_variance = target.apply(_explained_variance, value, batch_size=[])  # dim 0 reduced
                else:
                    explained_variance = _explained_variance(target, value)
        return loss, clip_fraction, explained_variance


class ClipPPOLoss(PPOLoss):
    """Clipped PPO: ``-min(r * A, clip(r, 1 - eps_low, 1 + eps_high) * A)``, a drop-in for
    :class:`torchrl.objectives.ClipPPOLoss` (same arguments, defaults, keys and outputs).

    ``r = pi / pi_old`` (``pi / pi_prox`` with ``delay_actor``, the surrogate then weighted
    by ``pi_prox / pi_old``). Besides :class:`PPOLoss`'s outputs it writes
    ``clip_fraction`` (share of clipped ratios), ``ESS`` (effective sample size of the
    behaviour ratios over the first batch dim, divided by its size), ``max_ratio`` and
    ``mean_ratio``.

    Keyword Args:
        clip_epsilon: ``0.2``; a float ``x`` clips to ``[1 - x, 1 + x]``, a tuple
            ``(low, high)`` to ``[1 - low, 1 + high]`` (the ``clip_epsilon_low`` /
            ``clip_epsilon_high`` buffers).
        clip_value: a float clips ``V(s)`` around the input's ``value``; ``True`` uses
            ``clip_epsilon`` (a float only); ``False``/``None`` no clipping.
        others: as :class:`PPOLoss` (``functional``, ``value_key`` ... pass through ``**kwargs``).

    Example:
        >>> from torch import nn
        >>> from torchrl.data import Categorical
        >>> from pg_modules.modules import categorical_actor, value_critic
        >>> actor, critic = categorical_actor(nn.Linear(4, 2), Categorical(2)), value_critic(nn.Linear(4, 1))
        >>> loss = ClipPPOLoss(actor, critic, clip_epsilon=(0.2, 0.28))  # DAPO's clip-higher
        >>> [round(float(bound.exp()), 2) for bound in loss._clip_bounds]
        [0.8, 1.28]
        >>> loss.out_keys
        ['loss_objective', 'clip_fraction', 'entropy', 'loss_entropy', 'loss_critic', 'ESS', 'kl_approx', 'max_ratio', 'mean_ratio']
    """

    _schedulable_buffers = frozenset({"clip_epsilon", "clip_epsilon_low", "clip_epsilon_high"})
    loss_names = LOSS_NAMES["ClipPPOLoss"]
    _CLIP_EPSILON_BUFFERS = ("clip_epsilon", "clip_epsilon_low", "clip_epsilon_high")

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential | None = None,
        critic_network: TensorDictModule | None = None,
        *,
        clip_epsilon: float | tuple[float, float] = 0.2,
        entropy_bonus: bool = True,
        samples_mc_entropy: int = 1,
        entropy_coeff: float | Mapping[NestedKey, float] | None = None,
        critic_coeff: float | None = None,
        loss_critic_type: str = "smooth_l1",
        normalize_advantage: bool = False,
        normalize_advantage_exclude_dims: tuple[int, ...] = (),
        advantage_norm: ValueNorm | None = None,
        gamma: float | None = None,
        separate_losses: bool = False,
        reduction: str | None = None,
        clip_value: bool | float | None = None,
        delay_actor: bool = False,
        max_importance_ratio: float | None = None,
        device: torch.device | None = None,
        **kwargs,
    ):
        asymmetric = isinstance(clip_epsilon, (tuple, list))
        if isinstance(clip_value, bool):
            if not clip_value:
                clip_value = None
            elif isinstance(clip_epsilon, (tuple, list)):  # asymmetric
                raise ValueError(
                    "clip_value=True cannot infer the value-clip threshold from an asymmetric clip_epsilon tuple. "
                    "Pass an explicit float threshold instead, e.g. clip_value=0.2."
                )
            else:
                clip_value = clip_epsilon
        super().__init__(
            actor_network,
            critic_network,
            entropy_bonus=entropy_bonus,
            samples_mc_entropy=samples_mc_entropy,
            entropy_coeff=entropy_coeff,
            critic_coeff=critic_coeff,
            loss_critic_type=loss_critic_type,
            normalize_advantage=normalize_advantage,
            normalize_advantage_exclude_dims=normalize_advantage_exclude_dims,
            advantage_norm=advantage_norm,
            gamma=gamma,
            separate_losses=separate_losses,
            reduction=reduction,
            clip_value=clip_value,
            delay_actor=delay_actor,
            max_importance_ratio=max_importance_ratio,
            device=device,
            **kwargs,
        )
        device = self._buffer_device
        self._asymmetric_clip = asymmetric
        if isinstance(clip_epsilon, (tuple, list)):  # asymmetric
            if len(clip_epsilon) != 2:
                raise ValueError(f"clip_epsilon tuple must have length 2, got {clip_epsilon}.")
            low, high = float(clip_epsilon[0]), float(clip_epsilon[1])
            if low < 0 or high < 0:
                raise ValueError(f"clip_epsilon values must be non-negative, got ({low}, {high}).")
            if low >= 1.0:
                raise ValueError(f"clip_epsilon low must be < 1 (to keep 1 - eps_low > 0), got {low}.")
            self.register_buffer("clip_epsilon_low", torch.tensor(low, device=device))
            self.register_buffer("clip_epsilon_high", torch.tensor(high, device=device))
        else:
            self.register_buffer("clip_epsilon", torch.tensor(clip_epsilon, device=device))

    def __setattr__(self, name: str, value) -> None:
        # scheduling the other clip flavour would shadow the buffers the loss reads: fail loudly
        buffers = self.__dict__.get("_buffers")
        if (
            name in self._CLIP_EPSILON_BUFFERS
            and isinstance(value, (int, float))
            and buffers is not None
            and name not in buffers
            and any(other in buffers for other in self._CLIP_EPSILON_BUFFERS)
        ):
            built, schedule = (
                ("an asymmetric clip_epsilon tuple", "'clip_epsilon_low' / 'clip_epsilon_high'")
                if self._asymmetric_clip
                else ("a symmetric float clip_epsilon", "'clip_epsilon'")
            )
            raise AttributeError(
                f"Cannot schedule {name!r}: this {type(self).__name__} was built with {built}; schedule {schedule} instead."
            )
        super().__setattr__(name, value)

    @property
    def _clip_bounds(self):
        low, high = (self.clip_epsilon_low, self.clip_epsilon_high) if self._asymmetric_clip else (self.clip_epsilon,) * 2
        return (-low).log1p(), high.log1p()

    def _objective_stats(self) -> list:
        return ["clip_fraction"]

    def _ratio_stats(self) -> list:
        return ["ESS", "kl_approx", "max_ratio", "mean_ratio"]

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = tensordict.copy()
        advantage = self._normalized_advantage(tensordict)
        log_weight, dist, kl_approx, log_is_weight, trunk_output = self._log_weight(tensordict, advantage)
        # the clip acts on log_weight = log(pi / pi_prox); the surrogate is weighted by pi / pi_old
        log_behav_weight = log_weight if log_is_weight is None else log_weight + log_is_weight
        gain1 = log_behav_weight.exp() * advantage
        log_weight_clip = log_weight.clamp(*self._clip_bounds)
        clip_fraction = (log_weight_clip != log_weight).to(log_weight.dtype).mean()
        if log_is_weight is not None:
            log_weight_clip = log_weight_clip + log_is_weight
        gain2 = log_weight_clip.exp() * advantage
        gain = torch.stack([gain1, gain2], -1).min(dim=-1).values
        with torch.no_grad():
            ess = _effective_sample_size(log_behav_weight)
            ratio = log_behav_weight.exp()
        out = TensorDict(
            {
                "loss_objective": -gain,
                "clip_fraction": clip_fraction,
                "ESS": ess,
                "max_ratio": ratio.max(),
                "mean_ratio": ratio.mean(),
                "kl_approx": kl_approx.detach().mean(),
            },
            batch_size=[],
        )
        if self.entropy_bonus:
            self._add_entropy(out, dist, advantage.shape[:-1])
        if self._has_critic:
            self._add_critic_loss(out, tensordict, trunk_output)
        return self._reduce_losses(out, tensordict)

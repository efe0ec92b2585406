"""Monte-Carlo return estimator as a TorchRL value estimator (TensorDict wrapper)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torch.compiler import is_dynamo_compiling
from torchrl.objectives.value import ValueEstimatorBase

from pg_modules.advantages.functional import bootstrap_steps, discounted_return, masked_mean, standardize
from pg_modules.utils import with_params

__all__ = ["MonteCarloReturn", "BASELINES"]

#: Baselines subtracted from the return to form the advantage.
BASELINES = ("none", "batch_mean", "running_mean", "value")


class MonteCarloReturn(ValueEstimatorBase):
    """REINFORCE's return ``G`` (or ``G_t``) minus a baseline, written as ``"advantage"``.

    Reads ``("next", "reward")``, ``("next", "done")`` and ``("next", "terminated")``
    from a ``[*B, T]`` tensordict (several trajectories may follow each other along
    time) and writes ``"advantage"`` and ``"value_target"`` (the Monte-Carlo return, the
    regression target of a learned baseline). Keys are configurable with
    :meth:`set_keys`, exactly as on TorchRL's estimators (``advantage``,
    ``value_target``, ``value``, ``reward``, ``done``, ``terminated``), plus ``mask``:
    the entry that marks valid (non-padding) steps, ``("collector", "mask")`` by
    default, which TorchRL's losses honour too. It plugs into any TorchRL loss with
    ``loss.make_value_estimator(MonteCarloReturn(...))``.

    Args:
        gamma: discount factor in ``[0, 1]``.
        reward_to_go: weight each step by its reward-to-go ``G_t`` (causality) rather
            than by the total return of its episode.
        reset_on_reward: restart the return at every non-zero reward (Karpathy's Pong).
        baseline: one of :data:`BASELINES`: ``"none"``, ``"batch_mean"`` (mean return of
            the batch), ``"running_mean"`` (exponential moving average of past batches'
            mean return, taken before this batch updates it), ``"value"`` (a learned
            ``V(s)`` from ``value_network``).
        running_mean_decay: decay of the running-mean baseline, in ``[0, 1)``.
        standardize: standardize the advantage over the batch's valid steps. This
            removes the advantage's mean, so on top of it the constant baselines
            (``batch_mean``, ``running_mean``) change nothing; ``value`` still does.
        value_network: ``V(s)`` module writing ``"state_value"``; needed for
            ``baseline="value"``; with it, truncated episodes and the batch's unfinished
            last steps are bootstrapped from ``V(s_{T+1})``.
        device: device of the buffers.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"next": {
        ...     "reward": torch.ones(2, 3, 1),
        ...     "done": torch.tensor([[0, 0, 1], [0, 1, 0]]).bool().unsqueeze(-1),
        ...     "terminated": torch.tensor([[0, 0, 1], [0, 1, 0]]).bool().unsqueeze(-1),
        ... }}, [2, 3])
        >>> MonteCarloReturn(gamma=1.0)(td)["advantage"].squeeze(-1)
        tensor([[3., 2., 1.],
                [2., 1., 1.]])
    """

    @dataclass
    class _AcceptedKeys(ValueEstimatorBase._AcceptedKeys):
        """TorchRL's estimator keys, plus ``mask`` (valid steps, ``("collector", "mask")``)."""

        mask: NestedKey = ("collector", "mask")

    default_keys = _AcceptedKeys

    @property
    def out_keys(self):
        keys = [self.tensor_keys.advantage, self.tensor_keys.value_target]
        return keys + ([self.tensor_keys.value] if self.value_network is not None else [])

    def __init__(
        self,
        *,
        gamma: float = 0.99,
        reward_to_go: bool = True,
        reset_on_reward: bool = False,
        baseline: str = "none",
        running_mean_decay: float = 0.9,
        standardize: bool = False,
        value_network: TensorDictModule | None = None,
        device: torch.device | None = None,
    ):
        if not 0.0 <= float(gamma) <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        if baseline not in BASELINES:
            raise ValueError(f"baseline must be one of {BASELINES}, got {baseline!r}")
        if baseline == "value" and value_network is None:
            raise ValueError("baseline='value' needs a value_network (a critic V(s))")
        if not 0.0 <= running_mean_decay < 1.0:
            raise ValueError(f"running_mean_decay must be in [0, 1), got {running_mean_decay}")
        super().__init__(value_network=value_network, device=device)
        self.register_buffer("gamma", torch.tensor(float(gamma), device=self._device))
        self.reward_to_go = reward_to_go
        self.reset_on_reward = reset_on_reward
        self.baseline = baseline
        self.running_mean_decay = running_mean_decay
        self.standardize = standardize
        # NaN until the first batch initialises it; saved in the state_dict
        self.register_buffer("running_mean", torch.tensor(float("nan"), device=self._device))

    @property
    def in_keys(self):
        keys = [("next", self.tensor_keys.reward), ("next", self.tensor_keys.done), ("next", self.tensor_keys.terminated)]
        if self.value_network is not None:
            keys += list(self.value_network.in_keys) + [("next", k) for k in self.value_network.in_keys]
        return keys

    @dispatch
    @torch.no_grad()
    def forward(
        self,
        tensordict: TensorDictBase,
        *,
        params: TensorDictBase | None = None,
        target_params: TensorDictBase | None = None,
    ) -> TensorDictBase:
        """Writes ``advantage`` and ``value_target`` (and ``state_value`` with a critic) into ``tensordict``.

        ``params`` are the critic's functional parameters (as TorchRL losses pass them);
        ``target_params``, when given, are used for the bootstrap value ``V(s_{T+1})``.
        """
        if tensordict.batch_dims < 1:
            raise RuntimeError(f"expected a tensordict with a time dimension, got batch_size {tensordict.batch_size}")
        keys = self.tensor_keys
        reward = tensordict.get(("next", keys.reward))
        if reward.ndim == tensordict.batch_dims:
            if tensordict.batch_dims < 2 or tensordict.batch_size[-1] != 1:
                raise ValueError(
                    f"rewards need a trailing feature dimension, [*B, T, 1] as in TorchRL: "
                    f"got {tuple(reward.shape)} for a batch of {tuple(tensordict.batch_size)}"
                )
            # keyword-argument call: the batch size was inferred with the feature dim in it
            tensordict = tensordict.copy()
            tensordict.batch_size = tensordict.batch_size[:-1]
        time_dim = self._get_time_dim(None, tensordict)
        done = tensordict.get(("next", keys.done))
        terminated = tensordict.get(("next", keys.terminated), done)
        mask = tensordict.get(keys.mask, None)
        if mask is not None:
            mask = mask.reshape(reward.shape[: tensordict.batch_dims] + (1,) * (reward.ndim - tensordict.batch_dims))
        steps = dict(reset_on_reward=self.reset_on_reward, valid=mask, time_dim=time_dim)

        value = next_value = None
        if self.value_network is not None:
            value = self._value(tensordict, params)
            needs = bootstrap_steps(reward, done, terminated, **steps)
            next_value = self._bootstrap_value(tensordict, needs, target_params if target_params is not None else params)

        returns = discounted_return(
            reward, done, self.gamma, terminated=terminated, next_value=next_value, reward_to_go=self.reward_to_go, **steps
        )
        advantage = returns - self._baseline(returns, value, mask)
        if self.standardize:
            advantage = standardize(advantage, mask)
        if value is not None:
            tensordict.set(keys.value, value)
        tensordict.set(keys.advantage, advantage)
        tensordict.set(keys.value_target, returns)
        return tensordict

    def _baseline(self, returns, value, mask):
        if self.baseline == "none":
            return torch.zeros((), device=returns.device)
        if self.baseline == "value":
            return value
        batch_mean = masked_mean(returns, mask)
        if self.baseline == "batch_mean":
            return batch_mean
        # running mean: subtract the average of *past* batches, then fold this one in
        # the first batch starts the mean (branchless: a compiled graph cannot test the buffer)
        self.running_mean.copy_(torch.where(torch.isnan(self.running_mean), batch_mean, self.running_mean))
        baseline = self.running_mean.clone()
        self.running_mean.mul_(self.running_mean_decay).add_((1 - self.running_mean_decay) * batch_mean)
        return baseline

    def _value(self, tensordict, params):
        with with_params(self.value_network, params):
            return self.value_network(tensordict.select(*self.value_network.in_keys)).get(self.tensor_keys.value)

    def _bootstrap_value(self, tensordict, needs, params):
        """``V(s_{t+1})`` at the steps in ``needs``, zeros elsewhere: only those go through the critic."""
        needs = needs.reshape(tensordict.batch_size)
        next_value = torch.zeros(*tensordict.batch_size, 1, dtype=torch.get_default_dtype(), device=needs.device)
        if is_dynamo_compiling():  # no data-dependent shapes in a compiled graph: every next state, kept where needed
            with with_params(self.value_network, params):
                values = self.value_network(tensordict.get("next").select(*self.value_network.in_keys)).get(
                    self.tensor_keys.value
                )
            return torch.where(needs.unsqueeze(-1), values.to(next_value.dtype), next_value)
        if needs.any():
            next_td = tensordict.get("next")[needs].select(*self.value_network.in_keys)
            with with_params(self.value_network, params):
                values = self.value_network(next_td).get(self.tensor_keys.value)
            next_value[needs] = values.to(next_value.dtype)
        return next_value

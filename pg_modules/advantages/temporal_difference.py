"""TD(0), TD(1), TD(lambda), GAE and n-step estimators: TorchRL's, on our fast functional.

:class:`TD0`, :class:`TD1`, :class:`TDLambda` and :class:`GAE` subclass TorchRL's
``TD0Estimator``, ``TD1Estimator``, ``TDLambdaEstimator`` and ``GAE``: constructor
arguments and defaults, keys (``set_keys``, ``tensor_keys``, ``in_keys``/``out_keys``),
value-network calls (``params``/``target_params``, vmap, ``shifted``, chunking),
``differentiable`` and ``skip_existing`` are TorchRL's own. What we replace is the
math (:mod:`pg_modules.advantages.functional`: exact log-time scans instead of Python
loops or truncated kernels) and we add, on every estimator including :class:`NStep`
(which TorchRL has no counterpart for):

- ``critic_target``: what ``value_target`` (the critic's regression target) is.
  ``"td"`` (default, TorchRL's): the estimator's own bootstrapped return (TD(0), TD(1),
  TD(lambda), n-step return; ``advantage + value`` for GAE). ``"mc"``: the Monte-Carlo
  discounted return, bootstrapped only at truncations and at the batch's unfinished
  last step (:func:`~pg_modules.advantages.functional.td1_return_estimate`). The
  advantage is the estimator's either way.
- the ``mask`` key, ``("collector", "mask")`` by default: where the entry is present,
  padding steps (``False``) are cut off as TorchRL's ``GAE`` does for its ``valid``
  key: they get zero advantage and target, and the last valid step of a row
  bootstraps from its ``("next", value)``.

None of ours is registered in TorchRL's ``ValueEstimators`` table: a TorchRL loss's
``make_value_estimator(ValueEstimators.GAE)`` still builds TorchRL's (pass an instance or
the class of ours to use it there); our losses (:mod:`pg_modules.objectives`) build ours.
"""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, dispatch, skip_existing
from tensordict.utils import NestedKey
from torch import Tensor
from torch.compiler import is_dynamo_compiling
from torchrl.objectives.utils import hold_out_net
from torchrl.objectives.value import GAE as TorchRLGAE
from torchrl.objectives.value import TD0Estimator, TD1Estimator, TDLambdaEstimator, ValueEstimatorBase
from torchrl.objectives.value.advantages import (
    _self_set_grad_enabled,
    _self_set_skip_existing,
    _standardize_by_group,
)

from pg_modules.advantages.functional import (
    generalized_advantage_estimate,
    nstep_return_estimate,
    segment_ends,
    td0_return_estimate,
    td1_return_estimate,
    td_lambda_return_estimate,
)
from pg_modules.advantages.monte_carlo import MonteCarloReturn
from pg_modules.utils import tensor_module, with_params

__all__ = ["TD0", "TD1", "TDLambda", "GAE", "NStep", "CRITIC_TARGETS"]

#: Values of ``critic_target``: the estimator's own bootstrapped return, or the Monte-Carlo one.
CRITIC_TARGETS = ("td", "mc")

_MASK_KEY: NestedKey = ("collector", "mask")


def _check_critic_target(critic_target: str) -> str:
    if critic_target not in CRITIC_TARGETS:
        raise ValueError(f"critic_target must be one of {CRITIC_TARGETS}, got {critic_target!r}")
    return critic_target


def _held_out(net, params):
    """Context running the value network ``net`` with ``params``, or, without them, with its own
    parameters held out of the graph as TorchRL does (``hold_out_net``; nothing to hold out
    under ``no_grad``)."""
    if params is not None:
        return with_params(net, params)
    return hold_out_net(net) if torch.is_grad_enabled() else nullcontext()


def _same_parameters(params, target_params) -> bool:
    """Whether the bootstrap runs with the same parameters as ``V(s_t)``: no target params, or
    target params that are the same tensors (a loss without ``delay_value`` passes a detached view)."""
    if target_params is None or target_params is params:
        return True
    if params is None or is_dynamo_compiling():  # no storage comparison in a compiled graph: two passes
        return False
    mine, theirs = params.values(True, True), target_params.values(True, True)
    return all(a.data_ptr() == b.data_ptr() and a.shape == b.shape for a, b in zip(mine, theirs, strict=True))


class _Estimator:
    """What our estimators share: ``critic_target``, the collector mask, the value-network call."""

    critic_target: str

    # set by TorchRL's ValueEstimatorBase, the other base of every concrete estimator
    tensor_keys: _Keys | _GAEKeys
    gamma: Tensor
    differentiable: bool
    value_network: TensorDictModule | None
    shifted: bool
    skip_existing: bool | None
    value_chunk_size: int | None
    num_chunks: int | None

    if TYPE_CHECKING:  # TorchRL's ValueEstimatorBase methods, declared for the type checker only (no runtime override)

        @staticmethod
        def _expand_to_match(source: Tensor, target: Tensor) -> Tensor: ...

        def _mask_shifted_output(self, tensordict: TensorDictBase, valid: Tensor | None) -> None: ...

        def _next_value(self, tensordict: TensorDictBase, target_params: TensorDictBase | None, kwargs: dict) -> Tensor: ...

    def _collector_mask(self, tensordict: TensorDictBase, like: Tensor) -> Tensor | None:
        mask = tensordict.get(self.tensor_keys.mask, None)
        return None if mask is None else self._expand_to_match(mask.bool(), like)

    def _values(self, tensordict, params, target_params):
        """``V(s_t)``, ``V(s_{t+1})`` (detached) and the shifted path's valid mask, as TorchRL gets them."""
        if self.is_stateless and params is None:
            raise RuntimeError("Expected params to be passed to advantage module but got none.")
        keys = self.tensor_keys
        if self.value_network is None:
            value, next_value = tensordict.get(keys.value, None), tensordict.get(("next", keys.value), None)
            for key, tensor in ((keys.value, value), (("next", keys.value), next_value)):
                if tensor is None:
                    raise ValueError(f"The tensor with key {key} is missing, and no value network was provided.")
            return value, next_value, tensordict.get("shifted_valid", None)
        if params is not None and torch.is_grad_enabled():
            # (under no_grad, the non-differentiable default, detached or not computes the same
            # values and no graph; keeping the loss's own tensors lets _values_one_pass skip the swap)
            params = params.detach()
        if (
            _same_parameters(params, target_params)
            and not self.shifted
            and self.value_chunk_size is None
            and self.num_chunks is None
        ):
            return self._values_one_pass(tensordict, params)
        if params is not None and target_params is None:
            target_params = params.clone(False)
        own_params = params is None and target_params is None
        with hold_out_net(self.value_network) if own_params else nullcontext():
            value, next_value, shifted_valid = self._call_value_nets(
                data=tensordict,
                params=params,
                next_params=target_params,
                single_call=self.shifted,
                value_key=keys.value,
                detach_next=True,
                vmap_randomness=self.vmap_randomness,
            )
        if shifted_valid is not None:
            tensordict.set("shifted_valid", shifted_valid)
        return value, next_value, shifted_valid

    def _values_one_pass(self, tensordict, params):
        """``V(s_t)`` and ``V(s_{t+1})`` with the same parameters: one forward pass over both
        stacked, where TorchRL vmaps over two parameter sets (several times faster on the
        small batches of A2C)."""
        keys, net = self.tensor_keys, self.value_network
        kept = None
        if skip_existing():  # skip_existing=True (or TorchRL's global switch): values already there are kept
            kept, next_value = tensordict.get(keys.value, None), tensordict.get(("next", keys.value), None)
            if kept is not None and next_value is not None:
                return kept, next_value.detach(), None
        plain = tensor_module(net, keys.value)
        if tensordict.ndim >= 1 and len(net.in_keys) == 1:
            key = net.in_keys[0]
            state, next_state = tensordict.get(key), tensordict.get("next").get(key)
            if kept is not None or state[(0,) * tensordict.ndim].numel() >= REUSE_NEXT_STATE_FEATURES:
                if plain is None:  # e.g. a shared trunk and its value head: run it on tensordicts

                    def plain(states, _net=net, _key=key):
                        return _net(TensorDict({_key: states}, states.shape[: states.ndim - state.ndim + tensordict.ndim])).get(
                            keys.value
                        )

                with _held_out(net, params):
                    value, next_value = _values_reusing_next_states(
                        plain, state, next_state, self._get_time_dim(None, tensordict), value=kept
                    )
                tensordict.set(keys.value, value)
                tensordict.set(("next", keys.value), next_value)
                return value, next_value, None
        if plain is not None:
            # a one-in one-out TensorDictModule (ValueOperator): its module on the two observation
            # tensors stacked (the same inputs and operations as on two stacked tensordicts)
            key = net.in_keys[0]
            states = torch.stack([tensordict.get(key), tensordict.get("next").get(key)], 0)
        else:
            root, following = tensordict.select(*net.in_keys), tensordict.get("next").select(*net.in_keys, strict=False)
            if "is_init" in root.keys():
                # a recurrent critic: a trajectory that begins at step t begins at its next state too,
                # else the next-state pass carries the hidden state across episode ends (TorchRL's rule)
                following.set("is_init", following.get("is_init", torch.zeros_like(root.get("is_init"))) | root.get("is_init"))
            states = torch.stack([root, following], 0)
        # the critic's own parameters are held out of the graph, as TorchRL does (functional
        # losses pass detached ones)
        with _held_out(net, params):
            both = plain(states) if plain is not None else net(states).get(keys.value)
        value, next_value = both[0], both[1].detach()
        tensordict.set(keys.value, value)
        tensordict.set(("next", keys.value), next_value)
        return value, next_value, None

    def _discount(self, tensordict: TensorDictBase, reward: Tensor) -> Tensor:
        """``gamma`` on the reward's device, ``gamma ** steps_to_next_obs`` where that entry exists."""
        if self.gamma.device != reward.device:
            self.gamma = self.gamma.to(reward.device)
        steps = tensordict.get(self.tensor_keys.steps_to_next_obs, None)
        return self.gamma if steps is None else self.gamma ** steps.view_as(reward)

    def _mc_return(self, gamma, next_value, reward, done, terminated, time_dim) -> Tensor:
        return td1_return_estimate(gamma, next_value, reward, done, terminated, time_dim=time_dim)


#: observations of at least this many features (images) let :func:`_values_reusing_next_states`
#: skip the critic on next states that are the following step's states: comparing them costs far
#: less than the network there; below it (CartPole, MuJoCo) one stacked pass is cheaper
REUSE_NEXT_STATE_FEATURES = 1024


def _values_reusing_next_states(
    critic, state: Tensor, next_state: Tensor, time_dim: int, value: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """``V(s_t)`` and ``V(s'_t)`` (detached) where, along ``time_dim``, ``s'_t`` is mostly
    ``s_{t+1}`` (a rollout: every step but the episode ends and the batch's last step): the
    critic runs on every ``s_t`` (unless ``value`` gives them: the collector's, kept under
    ``skip_existing``) and on the ``s'_t`` that differ from ``s_{t+1}`` only, found by
    comparing them, so the values are those of the inputs, whatever the data (PPO on Atari: ~1030
    instead of 2048 critic passes per 8 x 128 batch)."""
    T = state.shape[time_dim]
    same = _rows_equal(next_state.narrow(time_dim, 0, T - 1), state.narrow(time_dim, 1, T - 1), time_dim + 1)
    need = torch.cat([~same, torch.ones_like(same.narrow(time_dim, 0, 1))], time_dim)
    if value is None:
        value = critic(state)
    next_value = torch.cat([value.narrow(time_dim, 1, T - 1), torch.empty_like(value.narrow(time_dim, 0, 1))], time_dim).detach()
    next_value[need] = critic(next_state[need]).detach().to(next_value.dtype)
    return value, next_value


def _rows_equal(a: Tensor, b: Tensor, start_dim: int) -> Tensor:
    """``(a == b)`` over all the dims from ``start_dim`` on; integer rows (uint8 frames) are compared
    8 bytes at a time where their memory allows it (the same answer: integers are equal where their
    bytes are), 3.4x faster for A2C's Pong batch (docs/design.md, "Next states that are the following
    step's")."""
    a, b = a.flatten(start_dim), b.flatten(start_dim)
    if a.dtype == b.dtype and not a.dtype.is_floating_point and not a.dtype.is_complex and a.element_size() < 8:
        try:
            a, b = a.view(torch.int64), b.view(torch.int64)
        except RuntimeError:  # rows not in whole, aligned 8-byte words: compared as they are
            pass
    return (a == b).all(-1)


class _TDFamily(_Estimator):
    """Forward and ``value_estimate`` of the estimators whose advantage is ``return - V(s)``."""

    #: clamp of the reward standard deviation with ``average_rewards`` (TorchRL's, per class)
    _reward_std_min = 1e-5

    def _estimator_return(self, gamma, next_value, reward, done, terminated, time_dim) -> Tensor:
        raise NotImplementedError

    def _returns(self, tensordict, next_value, time_dim):
        """The estimator's return, the critic target and the valid-step mask (``None``: all valid)."""
        keys = self.tensor_keys
        reward = tensordict.get(("next", keys.reward))
        gamma = self._discount(tensordict, reward)
        if self.average_rewards:
            groups = self._group_ids(tensordict)
            if groups is None:
                reward = (reward - reward.mean()) / reward.std().clamp_min(self._reward_std_min)
            else:
                reward = _standardize_by_group(reward, groups, eps=self._reward_std_min)
            tensordict.set(("next", keys.reward), reward)  # as TorchRL: later readers see them
        time_dim = self._get_time_dim(time_dim, tensordict)
        data = self._prepare_shifted_tensordict(tensordict, tensordict.get("shifted_valid", None), time_dim)
        reward = data.get(("next", keys.reward))
        done = data.get(("next", keys.done))
        terminated = data.get(("next", keys.terminated), default=done)
        valid = self._collector_mask(tensordict, reward)
        if valid is not None:
            # padding: no reward, no value, and a boundary after the last valid step
            reward, next_value = reward.masked_fill(~valid, 0), next_value.masked_fill(~valid, 0)
            done = segment_ends(reward, done, valid=valid, time_dim=time_dim)
        own = self._estimator_return(gamma, next_value, reward, done, terminated, time_dim)
        if self.critic_target == "td":
            return own, own, valid
        return own, self._mc_return(gamma, next_value, reward, done, terminated, time_dim), valid

    @_self_set_skip_existing
    @_self_set_grad_enabled
    @dispatch
    def forward(
        self,
        tensordict: TensorDictBase,
        *,
        params: TensorDictBase | None = None,
        target_params: TensorDictBase | None = None,
    ) -> TensorDictBase:
        """Writes ``advantage`` (return - V(s)) and ``value_target`` (per ``critic_target``)."""
        if tensordict.batch_dims < 1:
            raise RuntimeError(f"expected a tensordict with a time dimension, got batch_size {tensordict.batch_size}")
        value, next_value, _ = self._values(tensordict, params, target_params)
        own, target, valid = self._returns(tensordict, next_value, None)
        advantage = own - value
        if valid is not None:
            advantage, target = advantage.masked_fill(~valid, 0), target.masked_fill(~valid, 0)
        tensordict.set(self.tensor_keys.advantage, advantage)
        tensordict.set(self.tensor_keys.value_target, target)
        self._mask_shifted_output(tensordict, tensordict.get("shifted_valid", None))
        return tensordict

    def value_estimate(
        self,
        tensordict: TensorDictBase,
        target_params: TensorDictBase | None = None,
        next_value: Tensor | None = None,
        time_dim: int | None = None,
        **kwargs,
    ) -> Tensor:
        """The critic target (``critic_target``), from ``next_value`` or the value network on ``"next"``."""
        if next_value is None:
            next_value = self._next_value(tensordict, target_params, kwargs=kwargs)
        _, target, valid = self._returns(tensordict, next_value, time_dim)
        return target if valid is None else target.masked_fill(~valid, 0)


#: TorchRL's estimator keys plus ``mask``: the same keys as :class:`MonteCarloReturn`'s
_Keys = MonteCarloReturn._AcceptedKeys


class TD0(_TDFamily, TD0Estimator):
    """TorchRL's ``TD0Estimator`` (one-step return ``r + gamma V(s')``) plus ``critic_target``.

    Takes every keyword argument of ``torchrl.objectives.value.TD0Estimator`` (``gamma``,
    ``value_network``, ``shifted``, ``average_rewards``, ``differentiable``,
    ``skip_existing``, ``device``, ...) with its defaults, and ``critic_target``
    (:data:`CRITIC_TARGETS`; see the module docstring).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> critic = TensorDictModule(torch.nn.Linear(3, 1), in_keys=["obs"], out_keys=["state_value"])
        >>> td = TensorDict({"obs": torch.randn(2, 5, 3), "next": {"obs": torch.randn(2, 5, 3),
        ...     "reward": torch.ones(2, 5, 1), "done": torch.zeros(2, 5, 1, dtype=torch.bool),
        ...     "terminated": torch.zeros(2, 5, 1, dtype=torch.bool)}}, [2, 5])
        >>> TD0(gamma=0.9, value_network=critic)(td)["advantage"].shape
        torch.Size([2, 5, 1])
    """

    _AcceptedKeys = _Keys
    default_keys = _Keys

    def __init__(self, *, critic_target: str = "td", **kwargs):
        super().__init__(**kwargs)
        self.critic_target = _check_critic_target(critic_target)

    def _estimator_return(self, gamma, next_value, reward, done, terminated, time_dim):
        return td0_return_estimate(gamma, next_value, reward, terminated)


class TD1(_TDFamily, TD1Estimator):
    """TorchRL's ``TD1Estimator`` (bootstrapped Monte-Carlo return) plus ``critic_target``.

    Takes every keyword argument of ``torchrl.objectives.value.TD1Estimator`` with its
    defaults, and ``critic_target`` (for TD(1) both targets coincide).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"state_value": torch.zeros(1, 3, 1), "next": {"state_value": torch.zeros(1, 3, 1),
        ...     "reward": torch.ones(1, 3, 1), "done": torch.zeros(1, 3, 1, dtype=torch.bool),
        ...     "terminated": torch.zeros(1, 3, 1, dtype=torch.bool)}}, [1, 3])
        >>> TD1(gamma=0.5, value_network=None)(td)["value_target"].squeeze(-1)
        tensor([[1.7500, 1.5000, 1.0000]])
    """

    _AcceptedKeys = _Keys
    default_keys = _Keys

    def __init__(self, *, critic_target: str = "td", **kwargs):
        super().__init__(**kwargs)
        self.critic_target = _check_critic_target(critic_target)

    def _estimator_return(self, gamma, next_value, reward, done, terminated, time_dim):
        return td1_return_estimate(gamma, next_value, reward, done, terminated, time_dim=time_dim)


class TDLambda(_TDFamily, TDLambdaEstimator):
    """TorchRL's ``TDLambdaEstimator`` on our exact scan, plus ``critic_target``.

    Takes every keyword argument of ``torchrl.objectives.value.TDLambdaEstimator``
    (``gamma``, ``lmbda``, ``value_network``, ...) with its defaults, and
    ``critic_target``. TorchRL's ``vectorized`` flag is accepted and has no effect: the
    scan is both exact and vectorised.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"state_value": torch.zeros(1, 3, 1), "next": {"state_value": torch.ones(1, 3, 1),
        ...     "reward": torch.ones(1, 3, 1), "done": torch.zeros(1, 3, 1, dtype=torch.bool),
        ...     "terminated": torch.zeros(1, 3, 1, dtype=torch.bool)}}, [1, 3])
        >>> est = TDLambda(gamma=0.5, lmbda=0.5, value_network=None, critic_target="mc")
        >>> est(td)["value_target"].squeeze(-1)  # Monte-Carlo, bootstrapped at the batch end
        tensor([[1.8750, 1.7500, 1.5000]])
    """

    _AcceptedKeys = _Keys
    default_keys = _Keys
    _reward_std_min = 1e-4

    def __init__(self, *, critic_target: str = "td", **kwargs):
        super().__init__(**kwargs)
        self.critic_target = _check_critic_target(critic_target)

    def _discount(self, tensordict, reward):
        if self.lmbda.device != reward.device:
            self.lmbda = self.lmbda.to(reward.device)
        return super()._discount(tensordict, reward)

    def _estimator_return(self, gamma, next_value, reward, done, terminated, time_dim):
        return td_lambda_return_estimate(gamma, self.lmbda, next_value, reward, done, terminated, time_dim=time_dim)


class NStep(_TDFamily, ValueEstimatorBase):
    """n-step return ``sum_{k<n} gamma^k r_{t+k} + gamma^n V(s_{t+n})`` as a TorchRL estimator.

    Windows stop at trajectory ends: after a termination nothing is added, after a
    truncation or the batch's unfinished last step ``V(s')`` of that step is
    (:func:`~pg_modules.advantages.functional.nstep_return_estimate`). ``n = 1`` is
    :class:`TD0`, ``n >= T`` is :class:`TD1`. Writes ``advantage`` (return - V(s)) and
    ``value_target`` (per ``critic_target``).

    Args:
        gamma: discount factor.
        n: number of steps before bootstrapping, ``>= 1``.
        value_network: the critic ``V(s)``; ``None`` reads ``state_value`` and
            ``("next", "state_value")`` from the input.
        average_rewards: standardize the rewards first, as TorchRL's TD estimators.
        critic_target: :data:`CRITIC_TARGETS`.
        time_dim: the time dimension of the input (TorchRL's rule when ``None``).
        **kwargs: TorchRL's common estimator arguments (``shifted``, ``differentiable``,
            ``skip_existing``, ``device``, ``deactivate_vmap``, ``value_chunk_size``,
            ``num_chunks``, ``value_chunk_dim``, ``shifted_budget``, ``group_key``).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"state_value": torch.zeros(1, 4, 1), "next": {"state_value": torch.full((1, 4, 1), 8.0),
        ...     "reward": torch.ones(1, 4, 1), "done": torch.zeros(1, 4, 1, dtype=torch.bool),
        ...     "terminated": torch.zeros(1, 4, 1, dtype=torch.bool)}}, [1, 4])
        >>> NStep(gamma=0.5, n=2, value_network=None)(td)["value_target"].squeeze(-1)
        tensor([[3.5000, 3.5000, 3.5000, 5.0000]])
    """

    _AcceptedKeys = _Keys
    default_keys = _Keys

    def __init__(
        self,
        *,
        gamma: float | Tensor,
        n: int,
        value_network: TensorDictModule | None,
        average_rewards: bool = False,
        critic_target: str = "td",
        time_dim: int | None = None,
        **kwargs,
    ):
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        super().__init__(value_network=value_network, **kwargs)
        self.register_buffer("gamma", torch.as_tensor(gamma, device=self._device).clone())
        self.n = n
        self.average_rewards = average_rewards
        self.critic_target = _check_critic_target(critic_target)
        self.time_dim = time_dim

    def _estimator_return(self, gamma, next_value, reward, done, terminated, time_dim):
        return nstep_return_estimate(gamma, self.n, next_value, reward, done, terminated, time_dim=time_dim)


@dataclass
class _GAEKeys(TorchRLGAE._AcceptedKeys):
    """TorchRL's GAE keys (with ``valid``), plus ``mask`` (``("collector", "mask")``)."""

    mask: NestedKey = _MASK_KEY


class GAE(_Estimator, TorchRLGAE):
    """TorchRL's ``GAE`` on our exact scan, plus ``critic_target`` and the collector mask.

    Takes every keyword argument of ``torchrl.objectives.value.GAE`` (``gamma``,
    ``lmbda``, ``value_network``, ``average_gae``, ``differentiable``, ``shifted``,
    ``auto_reset_env``, ``time_dim``, ...) with its defaults, and ``critic_target``:
    ``"td"`` writes TorchRL's ``value_target = advantage + V(s)`` (the TD(lambda)
    return), ``"mc"`` the bootstrapped Monte-Carlo return. TorchRL's ``valid`` key
    (``set_keys(valid=...)``) works as in TorchRL, and ``("collector", "mask")`` the
    same way where present. ``vectorized`` is accepted and has no effect.
    ``value_estimate`` returns exactly the ``value_target`` that ``forward`` writes
    (``auto_reset_env`` included, which TorchRL's ``value_estimate`` ignores).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> critic = TensorDictModule(torch.nn.Linear(3, 1), in_keys=["obs"], out_keys=["state_value"])
        >>> td = TensorDict({"obs": torch.randn(2, 5, 3), "next": {"obs": torch.randn(2, 5, 3),
        ...     "reward": torch.ones(2, 5, 1), "done": torch.zeros(2, 5, 1, dtype=torch.bool),
        ...     "terminated": torch.zeros(2, 5, 1, dtype=torch.bool)}}, [2, 5])
        >>> gae = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=True)
        >>> sorted(gae(td).keys(include_nested=False))
        ['advantage', 'next', 'obs', 'state_value', 'value_target']
    """

    _AcceptedKeys = _GAEKeys
    default_keys = _GAEKeys

    def __init__(self, *, critic_target: str = "td", **kwargs):
        super().__init__(**kwargs)
        self.critic_target = _check_critic_target(critic_target)

    def _valid_mask(self, tensordict, shifted_valid, value):
        """TorchRL's valid mask (``valid`` key, shifted path) and our collector mask."""
        valid = super()._valid_mask(tensordict, shifted_valid, value)
        mask = self._collector_mask(tensordict, value)
        if mask is None or valid is None:
            return valid if mask is None else mask
        return valid & mask

    def _advantage_and_target(self, tensordict, params, target_params, time_dim):
        """TorchRL's GAE preparation (value net, shifted path, masks, ``auto_reset_env``), our math.

        Returns ``(advantage, critic_target, valid, shifted_valid)``.
        """
        if tensordict.batch_dims < 1:
            raise RuntimeError(f"expected a tensordict with a time dimension, got batch_size {tensordict.batch_size}")
        self._validate_recurrent_inputs(tensordict, time_dim)
        keys = self.tensor_keys
        reward = tensordict.get(("next", keys.reward))
        gamma = self._discount(tensordict, reward)
        if self.lmbda.device != reward.device:
            self.lmbda = self.lmbda.to(reward.device)
        value, next_value, shifted_valid = self._values(tensordict, params, target_params)
        time_dim = self._get_time_dim(time_dim, tensordict)
        data = self._prepare_shifted_tensordict(tensordict, shifted_valid, time_dim)
        reward = data.get(("next", keys.reward))
        done = data.get(("next", keys.done))
        terminated = data.get(("next", keys.terminated), default=done)
        reward, done, terminated = self._prepare_signals(reward, done, terminated, value)
        valid = self._valid_mask(tensordict, shifted_valid, value)
        value, next_value, reward = self._zero_invalid_values(value, next_value, reward, valid)
        if self.auto_reset_env:
            truncated = self._broadcast_optional(tensordict.get(("next", "truncated")), value)
            if truncated.any():
                reward = reward + gamma * value * truncated
            terminated = done
        # padding stops the recursion; the last valid step keeps its bootstrap
        done = self._apply_valid_boundaries(done, valid, time_dim)
        advantage, value_target = generalized_advantage_estimate(
            gamma, self.lmbda, value, next_value, reward, done, terminated, time_dim=time_dim
        )
        if self.critic_target == "mc":
            value_target = self._mc_return(gamma, next_value, reward, done, terminated, time_dim)
        return advantage, value_target, valid, shifted_valid

    @_self_set_skip_existing
    @_self_set_grad_enabled
    @dispatch
    def forward(
        self,
        tensordict: TensorDictBase,
        *,
        params: TensorDictBase | None = None,
        target_params: TensorDictBase | None = None,
        time_dim: int | None = None,
    ) -> TensorDictBase:
        """Writes ``advantage`` (standardized with ``average_gae``) and ``value_target``."""
        advantage, value_target, valid, shifted_valid = self._advantage_and_target(tensordict, params, target_params, time_dim)
        if self.average_gae:
            advantage = self._normalize_advantage(advantage, valid, groups=self._group_ids(tensordict))
        tensordict.set(self.tensor_keys.advantage, advantage)
        tensordict.set(self.tensor_keys.value_target, value_target)
        self._mask_shifted_output(tensordict, shifted_valid)
        self._mask_invalid_output(tensordict, valid)
        return tensordict

    def value_estimate(
        self,
        tensordict: TensorDictBase,
        params: TensorDictBase | None = None,
        target_params: TensorDictBase | None = None,
        time_dim: int | None = None,
        **kwargs,
    ) -> Tensor:
        """The critic target that :meth:`forward` writes as ``value_target``."""
        _, value_target, valid, _ = self._advantage_and_target(tensordict, params, target_params, time_dim)
        if valid is not None:
            value_target = value_target.masked_fill(~self._expand_to_match(valid, value_target), 0)
        return value_target

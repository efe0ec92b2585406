"""Pure tensor functions for returns and advantages (no TensorDict, no modules).

Two families live here: the Monte-Carlo returns of REINFORCE (:func:`discounted_return`
and its helpers) and the temporal-difference estimators, which take exactly the
arguments, in the same order, of :mod:`torchrl.objectives.value.functional` and return
the same things, so that they swap in for TorchRL's
(:func:`generalized_advantage_estimate`, :func:`td0_return_estimate`,
:func:`td1_return_estimate`, :func:`td_lambda_return_estimate` and their ``*_advantage_*``
twins), plus the n-step return (:func:`nstep_return_estimate`), which TorchRL lacks.

Every multi-step estimator is a reverse linear recurrence ``x_t = b_t + a_t * x_{t+1}``
(``a_t`` is zero where a trajectory ends). :func:`reverse_linear_scan` solves it with a
Hillis-Steele doubling scan: ``ceil(log2 T)`` vectorised steps instead of ``T`` Python
iterations, exact (no ``gamma ** -t`` rescaling, no truncated kernel), differentiable,
on any device; short batches (up to :data:`SHORT_SCAN` steps) take a plain loop, cheaper there.

Layout follows :mod:`torchrl.objectives.value.functional`: tensors are ``[*B, T, F]``
with time at ``time_dim`` (``-2`` by default) and a trailing feature dimension (``F = 1``
for rewards). Several trajectories may sit one after the other along the time
dimension: ``done`` marks the last step of each one. The last step of the batch is
always treated as the end of a segment (a batch that stops mid-episode).

Example:
    >>> import torch
    >>> reward = torch.ones(1, 4, 1)
    >>> done = torch.tensor([False, True, False, False]).view(1, 4, 1)
    >>> discounted_return(reward, done, gamma=0.5).squeeze(-1)
    tensor([[1.5000, 1.0000, 1.5000, 1.0000]])
    >>> discounted_return(reward, done, gamma=0.5, reward_to_go=False).squeeze(-1)
    tensor([[1.5000, 1.5000, 1.5000, 1.5000]])
"""

from __future__ import annotations

import functools
import inspect
import warnings
from collections.abc import Callable

import torch
from torch import Tensor

__all__ = [
    "segment_ends",
    "bootstrap_steps",
    "discounted_return",
    "masked_mean",
    "standardize",
    "reverse_linear_scan",
    "generalized_advantage_estimate",
    "td0_advantage_estimate",
    "td0_return_estimate",
    "td1_return_estimate",
    "td1_advantage_estimate",
    "td_lambda_return_estimate",
    "td_lambda_advantage_estimate",
    "nstep_return_estimate",
    "nstep_advantage_estimate",
    "vec_generalized_advantage_estimate",
    "vec_td1_return_estimate",
    "vec_td1_advantage_estimate",
    "vec_td_lambda_return_estimate",
    "vec_td_lambda_advantage_estimate",
]


def segment_ends(
    reward: Tensor,
    done: Tensor,
    *,
    reset_on_reward: bool = False,
    valid: Tensor | None = None,
    time_dim: int = -2,
) -> Tensor:
    """Boolean tensor marking the last step of every return segment.

    A segment ends where the episode ends (``done``), with ``reset_on_reward`` at every
    step with a non-zero reward (Karpathy's Pong: each point is a game), at the last
    step of the batch, and, given a ``valid`` mask (padding is ``False``), at the last
    valid step before padding and at every padding step.

    Example:
        >>> r = torch.tensor([[0.0], [1.0], [0.0], [0.0]])
        >>> d = torch.zeros(4, 1, dtype=torch.bool)
        >>> segment_ends(r, d, reset_on_reward=True, time_dim=0).squeeze(-1)
        tensor([False,  True, False,  True])
    """
    ends = done.bool()
    if reset_on_reward:
        ends = ends | (reward != 0)
    ends = ends.clone()
    ends.select(time_dim, -1).fill_(True)  # nothing after the batch's last step is known
    if valid is not None:
        valid = valid.bool().expand_as(ends)
        next_valid = torch.ones_like(valid)
        next_valid.narrow(time_dim, 0, valid.shape[time_dim] - 1).copy_(valid.narrow(time_dim, 1, valid.shape[time_dim] - 1))
        ends = ends | ~valid | ~next_valid
    return ends


def bootstrap_steps(
    reward: Tensor,
    done: Tensor,
    terminated: Tensor,
    *,
    reset_on_reward: bool = False,
    valid: Tensor | None = None,
    time_dim: int = -2,
) -> Tensor:
    """Where a return needs ``V(s_{t+1})``: segment ends that are not terminations.

    That is truncations, the batch's unfinished last step and the last valid step
    before padding; never a termination, a reward-reset point or a padding step.

    Example:
        >>> done = torch.tensor([[True], [False], [False]])
        >>> terminated = torch.tensor([[True], [False], [False]])
        >>> bootstrap_steps(torch.zeros(3, 1), done, terminated, time_dim=0).squeeze(-1)
        tensor([False, False,  True])
    """
    needs = segment_ends(reward, done, reset_on_reward=reset_on_reward, valid=valid, time_dim=time_dim)
    needs = needs & ~terminated.bool()
    if reset_on_reward:
        needs = needs & (reward == 0)
    if valid is not None:
        needs = needs & valid.bool().expand_as(needs)
    return needs


def discounted_return(
    reward: Tensor,
    done: Tensor,
    gamma: float | Tensor,
    *,
    terminated: Tensor | None = None,
    next_value: Tensor | None = None,
    reward_to_go: bool = True,
    reset_on_reward: bool = False,
    valid: Tensor | None = None,
    time_dim: int = -2,
) -> Tensor:
    """Discounted Monte-Carlo return of every step.

    ``reward_to_go=True`` gives ``G_t = sum_{k >= t} gamma^(k-t) r_k`` up to the end of
    the step's segment; ``reward_to_go=False`` gives every step the total discounted
    return of its segment, ``G = sum_k gamma^(k - start) r_k`` (the first step's
    reward-to-go), as in the plain REINFORCE estimator.

    Bootstrapping: where a segment ends without termination (:func:`bootstrap_steps`:
    a truncation ``done & ~terminated``, the batch's unfinished last step, the last
    valid step before padding) and ``next_value`` (``V(s_{t+1})`` for every step) is
    given, ``gamma * next_value`` is added at that end, as TorchRL's estimators do.
    Terminations and reward-reset points never bootstrap. Without ``next_value`` the
    return is the plain sum of the rewards that were seen.

    Args:
        reward: ``[*B, T, F]`` rewards.
        done: ``[*B, T, F]`` end-of-episode flags (termination or truncation).
        gamma: discount factor in ``[0, 1]``.
        terminated: ``[*B, T, F]`` termination flags; defaults to ``done`` (no truncation).
        next_value: ``[*B, T, F]`` value of the next state, used only where bootstrapping.
        reward_to_go: reward-to-go ``G_t`` (causality) or total segment return ``G``.
        reset_on_reward: end a segment at every non-zero reward.
        valid: ``[*B, T, F]`` (or broadcastable) mask of real steps; padding gets 0.
        time_dim: dimension of time.

    Returns:
        A tensor shaped like ``reward``.

    Example:
        >>> reward, done = torch.ones(1, 3, 1), torch.zeros(1, 3, 1, dtype=torch.bool)
        >>> discounted_return(reward, done, 0.5, next_value=torch.full((1, 3, 1), 4.0)).squeeze(-1)  # bootstraps the last step
        tensor([[2.2500, 2.5000, 3.0000]])
    """
    if reward.shape != done.shape:
        raise ValueError(f"reward and done must share a shape, got {tuple(reward.shape)} and {tuple(done.shape)}")
    if terminated is None:
        terminated = done
    ends_t = segment_ends(reward, done, reset_on_reward=reset_on_reward, valid=valid, time_dim=time_dim).movedim(time_dim, 0)
    r = reward.movedim(time_dim, 0)
    if valid is not None:
        r = torch.where(valid.bool().expand_as(reward).movedim(time_dim, 0), r, torch.zeros_like(r))
    if next_value is not None:
        needs = bootstrap_steps(reward, done, terminated, reset_on_reward=reset_on_reward, valid=valid, time_dim=time_dim)
        needs = needs.movedim(time_dim, 0)
        boot = torch.where(needs, next_value.movedim(time_dim, 0).to(r.dtype), torch.zeros_like(r))
    else:
        boot = torch.zeros_like(r)

    gamma = torch.as_tensor(gamma, dtype=r.dtype, device=r.device)
    # G_t = r_t + gamma * (boot_t if the segment ends at t else G_{t+1}): a reverse linear scan
    returns = reverse_linear_scan(torch.where(ends_t, 0, gamma), r + gamma * boot, time_dim=0)

    if not reward_to_go:
        # every step takes the return of its segment's first step
        starts = torch.ones_like(ends_t)
        starts[1:] = ends_t[:-1]
        steps = torch.arange(r.shape[0], device=r.device).view(-1, *([1] * (r.ndim - 1)))
        first = torch.where(starts, steps, torch.zeros_like(steps)).expand_as(r)
        first = torch.cummax(first, dim=0).values
        returns = returns.gather(0, first)
    return returns.movedim(0, time_dim)


def masked_mean(x: Tensor, mask: Tensor | None = None) -> Tensor:
    """Mean of ``x`` over the entries where ``mask`` is true (all entries when ``None``).

    Example:
        >>> masked_mean(torch.tensor([1.0, 3.0, 100.0]), torch.tensor([True, True, False]))
        tensor(2.)
    """
    if mask is None:
        return x.mean()
    mask = mask.expand_as(x)
    return (x * mask).sum() / mask.sum().clamp_min(1)


def standardize(x: Tensor, mask: Tensor | None = None, eps: float = 1e-8) -> Tensor:
    """Zero mean, unit standard deviation over the entries where ``mask`` is true.

    Masked-out entries are set to 0 so that padding never leaks into a loss.

    Example:
        >>> standardize(torch.tensor([1.0, 3.0]))
        tensor([-1.,  1.])
    """
    mean = masked_mean(x, mask)
    var = masked_mean((x - mean) ** 2, mask)
    out = (x - mean) / (var.sqrt() + eps)
    if mask is not None:
        out = torch.where(mask.expand_as(x), out, torch.zeros_like(out))
    return out


# ---------------------------------------------------------------------------
# Temporal-difference estimators (drop-in for torchrl.objectives.value.functional)
# ---------------------------------------------------------------------------
#
# Conventions, TorchRL's: tensors ``[*B, T, F]`` (time at ``time_dim``), all of one shape;
# several trajectories may follow each other along time. ``terminated`` (defaults to
# ``done``) cuts the bootstrap; a truncation (``done & ~terminated``) and the batch's
# unfinished last step bootstrap from ``next_state_value`` of that step. ``gamma`` and
# ``lmbda`` are Python numbers or tensors broadcastable to the inputs (a tensor shaped like
# ``done`` is a per-step value, tied to that step's transition).

_SHAPE_ERROR = "All input tensors (value, reward and done states) must share a unique shape."


def _check_shapes(*tensors: Tensor) -> None:
    if len({tuple(t.shape) for t in tensors}) != 1:
        raise RuntimeError(f"{_SHAPE_ERROR} Got {[tuple(t.shape) for t in tensors]}.")


def _time_axis(time_dim: int, like: Tensor) -> int:
    axis = time_dim + like.ndim if time_dim < 0 else time_dim
    if not 0 <= axis < like.ndim:
        raise RuntimeError(f"time_dim={time_dim} does not fit tensors of shape {tuple(like.shape)}")
    return axis


def _shift_back(x: Tensor, steps: int, dim: int) -> Tensor:
    """``x_{t+steps}`` at every ``t`` along ``dim``, zeros past the end."""
    T = x.shape[dim]
    if steps >= T:
        return torch.zeros_like(x)
    pad_shape = list(x.shape)
    pad_shape[dim] = steps
    return torch.cat([x.narrow(dim, steps, T - steps), x.new_zeros(pad_shape)], dim)


def _coefficient(x: float | Tensor, like: Tensor) -> Tensor:
    """``x`` (a number or a tensor, gradients kept) in ``like``'s dtype and device."""
    if isinstance(x, Tensor):
        return x.to(dtype=like.dtype, device=like.device)
    return torch.tensor(x, dtype=like.dtype, device=like.device)


def _with_last_step(ends: Tensor, dim: int) -> Tensor:
    """``ends`` with the batch's last step marked too (nothing after it is known)."""
    ends = ends.bool().clone()
    ends.select(dim, -1).fill_(True)
    return ends


def _compose_windows(a: Tensor, b: Tensor, length: int, dim: int) -> tuple[Tensor, Tensor]:
    """Composes ``length`` consecutive affine steps ``x -> b_t + a_t * x`` along ``dim``.

    Returns ``(A, B)`` with ``B_t = sum_{k=t}^{t+length-1} (prod_{j=t}^{k-1} a_j) b_k`` and
    ``A_t = prod_{j=t}^{t+length-1} a_j``; steps past the end count as ``a = b = 0``.
    Windows of length ``2^j`` are built by doubling (``A, B`` of ``[t, t+L)`` and of
    ``[t+L, t+2L)`` make ``[t, t+2L)``), and the binary digits of ``length`` are chained:
    ``O(log length)`` vectorised steps. Only products and sums of the inputs: exact up
    to float rounding, no cancellation, autograd-safe (no in-place writes).
    """
    T = b.shape[dim]
    a = a.expand_as(b)
    pow_a, pow_b, span = a, b, 1  # the current power-of-two window [t, t + span)
    acc: tuple[Tensor, Tensor] | None = None  # (A, B) of the windows chained so far, [t, t + acc_len)
    acc_len = 0
    while True:
        if length & span:
            if acc is None:
                acc = pow_a, pow_b
            elif acc_len < T:
                acc_a, acc_b = acc
                acc = acc_a * _shift_back(pow_a, acc_len, dim), acc_b + acc_a * _shift_back(pow_b, acc_len, dim)
            acc_len += span
        if span * 2 > length:
            assert acc is not None  # span is the top bit of length (>= 1), which set it above
            return acc
        if span < T:
            head = T - span  # the windows that do not run past the end
            doubled_b = pow_b.narrow(dim, 0, head) + pow_a.narrow(dim, 0, head) * pow_b.narrow(dim, span, head)
            doubled_a = pow_a.narrow(dim, 0, head) * pow_a.narrow(dim, span, head)
            pow_b = torch.cat([doubled_b, pow_b.narrow(dim, head, span)], dim)
            pow_a = torch.cat([doubled_a, torch.zeros_like(pow_a.narrow(dim, head, span))], dim)
        else:
            pow_a = torch.zeros_like(pow_a)  # every window runs past the end
        span *= 2


def _scan(decay: Tensor, value: Tensor, dim: int) -> Tensor:
    """Forward pass of :func:`reverse_linear_scan` (no autograd): Hillis-Steele doubling.

    After the step of span ``L``, entry ``t`` holds the composition of steps
    ``[t, t + 2L)``: ``b_t <- b_t + a_t b_{t+L}`` where ``t + L < T`` (the others already
    reach the end, ``x_T = 0``), ``a_t <- a_t a_{t+L}`` where a later step reads it. Each
    step reads one pair of tensors and writes the other (``out=``, at most two passes per
    step); the inputs are only read.
    """
    T = value.shape[dim]
    if T == 1:
        return value.clone()

    def buffer():
        return torch.empty_like(value, memory_format=torch.contiguous_format)

    buffers = [(buffer(), buffer()), (buffer(), buffer())]  # (a, b), written on alternate steps
    src_a, src_b = decay.expand_as(value), value
    span, step = 1, 0
    while span < T:
        dst_a, dst_b = buffers[step % 2]
        head = T - span  # entries whose window does not reach the end yet
        torch.addcmul(
            src_b.narrow(dim, 0, head), src_a.narrow(dim, 0, head), src_b.narrow(dim, span, head), out=dst_b.narrow(dim, 0, head)
        )
        dst_b.narrow(dim, head, span).copy_(src_b.narrow(dim, head, span))
        needed = T - 2 * span  # the next step reads the window products of [0, T - 2L) only
        if needed > 0:
            torch.mul(src_a.narrow(dim, 0, needed), src_a.narrow(dim, span, needed), out=dst_a.narrow(dim, 0, needed))
        src_a, src_b = dst_a, dst_b
        span, step = 2 * span, step + 1
    return src_b


class _ReverseLinearScan(torch.autograd.Function):
    """Exact gradients of ``x_t = b_t + a_t x_{t+1}``: with ``g`` the incoming gradient,
    ``lam_t = g_t + a_{t-1} lam_{t-1}`` (a scan forward in time, run as a reverse scan on
    flipped tensors), ``dL/db = lam``, ``dL/da_t = lam_t x_{t+1}``."""

    @staticmethod
    def forward(ctx, decay: Tensor, value: Tensor, dim: int) -> Tensor:
        x = _scan(decay, value, dim)
        ctx.save_for_backward(decay, x)
        ctx.dim = dim
        return x

    @staticmethod
    def backward(ctx, grad_x: Tensor):
        decay, x = ctx.saved_tensors
        dim = ctx.dim
        T = x.shape[dim]
        decay_before = torch.cat([torch.zeros_like(x.narrow(dim, 0, 1)), decay.expand_as(x).narrow(dim, 0, T - 1)], dim)
        lam = _scan(decay_before.flip(dim), grad_x.flip(dim), dim).flip(dim)
        grad_decay = None
        if ctx.needs_input_grad[0]:
            grad_decay = (lam * _shift_back(x, 1, dim)).sum_to_size(decay.shape)
        return grad_decay, lam, None


def reverse_linear_scan(decay: Tensor | float, value: Tensor, *, time_dim: int = -2) -> Tensor:
    """Solves ``x_t = value_t + decay_t * x_{t+1}`` backwards in time, with ``x_T = 0``.

    A Hillis-Steele doubling scan: ``ceil(log2 T)`` vectorised steps, exact (products and
    sums of the inputs only), with exact gradients (a custom backward that is itself a
    scan); up to :data:`SHORT_SCAN` steps, a plain loop, faster there. ``decay`` is broadcast to ``value`` (a number, a ``[*B, T, F]`` tensor, ...);
    put zeros in it where a trajectory ends.

    Example:
        >>> value = torch.ones(5, 1)
        >>> decay = torch.tensor([0.5, 0.5, 0.0, 0.5, 0.5]).view(5, 1)
        >>> reverse_linear_scan(decay, value, time_dim=0).squeeze(-1)
        tensor([1.7500, 1.5000, 1.0000, 1.5000, 1.0000])
    """
    dim = _time_axis(time_dim, value)
    decay = torch.as_tensor(decay, device=value.device)
    dtype = torch.promote_types(decay.dtype, value.dtype)
    if not dtype.is_floating_point:
        dtype = torch.get_default_dtype()
    if value.shape[dim] == 0:
        return value.to(dtype)
    if value.shape[dim] <= SHORT_SCAN:
        return _reverse_loop(decay.to(dtype), value.to(dtype), dim)
    return _ReverseLinearScan.apply(decay.to(dtype), value.to(dtype), dim)


SHORT_SCAN = 16
"""Up to this many steps :func:`reverse_linear_scan` runs the recurrence as a plain loop (autograd
through it), cheaper there than the scan's doubling steps (see docs/design.md)."""


def _reverse_loop(decay: Tensor, value: Tensor, dim: int) -> Tensor:
    # every step's slice in one unbind call each (T select calls per tensor cost more)
    values, decays = value.unbind(dim), decay.expand_as(value).unbind(dim)
    x = values[-1]
    steps = [x]
    for t in range(len(values) - 2, -1, -1):
        x = torch.addcmul(values[t], decays[t], x)
        steps.append(x)
    steps.reverse()
    return torch.stack(steps, dim)


def _per_step(x, like: Tensor) -> bool:
    return isinstance(x, Tensor) and x.shape == like.shape


def _scan_per_start(
    make_steps: Callable[..., tuple[Tensor, Tensor]], coefs: tuple[float | Tensor, ...], steps: tuple[Tensor, ...], dim: int
) -> Tensor:
    """TorchRL's ``rolling_gamma=False``: the return of start ``k`` discounts every later
    step with start ``k``'s coefficients. ``make_steps(*coefs, *steps)`` gives the
    recurrence's ``(a, b)``; it runs on time-first tensors, a ``[K, T, ...]`` batch of
    scans (``K`` starts against all ``T`` steps) per chunk of starts, chunks sized to
    bound memory."""
    like = steps[0]
    T = like.shape[dim]
    time_first = [s.movedim(dim, 0) for s in steps]
    coefs_t = [torch.as_tensor(c, device=like.device).expand(like.shape).movedim(dim, 0) for c in coefs]
    chunk = max(1, (1 << 22) // max(1, like.numel()))
    out = []
    for start in range(0, T, chunk):
        starts = torch.arange(start, min(start + chunk, T), device=like.device)
        a, b = make_steps(*(c[starts].unsqueeze(1) for c in coefs_t), *time_first)
        x = reverse_linear_scan(a, b.expand(len(starts), *b.shape[1:]), time_dim=1)
        out.append(x[torch.arange(len(starts), device=like.device), starts])
    return torch.cat(out, 0).movedim(0, dim)


def _resolve_rolling_gamma(rolling_gamma: bool | None, time_varying: bool, what: str) -> bool:
    if rolling_gamma is None:
        return True
    if not rolling_gamma and not time_varying:
        raise RuntimeError(f"rolling_gamma=False is expected only with time-sensitive {what} values")
    return rolling_gamma


def generalized_advantage_estimate(
    gamma: float | Tensor,
    lmbda: float | Tensor,
    state_value: Tensor,
    next_state_value: Tensor,
    reward: Tensor,
    done: Tensor,
    terminated: Tensor | None = None,
    *,
    time_dim: int = -2,
) -> tuple[Tensor, Tensor]:
    """Generalized advantage estimate (Schulman et al. 2016), TorchRL's signature.

    ``A_t = delta_t + gamma * lmbda * (1 - done_t) * A_{t+1}`` with
    ``delta_t = r_t + gamma * (1 - terminated_t) * V(s_{t+1}) - V(s_t)``, solved by
    :func:`reverse_linear_scan` (exact, unlike TorchRL's truncated-kernel
    ``vec_generalized_advantage_estimate``).

    Returns:
        ``(advantage, value_target)``, ``value_target = advantage + state_value``.

    Example:
        >>> value, next_value = torch.zeros(1, 3, 1), torch.ones(1, 3, 1)
        >>> reward = torch.ones(1, 3, 1)
        >>> done = torch.tensor([False, True, False]).view(1, 3, 1)
        >>> adv, target = generalized_advantage_estimate(0.5, 1.0, value, next_value, reward, done)
        >>> adv.squeeze(-1)
        tensor([[2.0000, 1.0000, 1.5000]])
    """
    if terminated is None:
        terminated = done
    _check_shapes(state_value, next_state_value, reward, done, terminated)
    delta = reward + torch.where(terminated.bool(), 0, gamma * next_state_value) - state_value
    decay = torch.where(done.bool(), 0, _coefficient(gamma * lmbda, delta))
    advantage = reverse_linear_scan(decay, delta, time_dim=time_dim)
    return advantage, advantage + state_value


def td0_return_estimate(
    gamma: float | Tensor,
    next_state_value: Tensor,
    reward: Tensor,
    terminated: Tensor | None = None,
    *,
    done: Tensor | None = None,
) -> Tensor:
    """TD(0) (one-step) return ``r_t + gamma * (1 - terminated_t) * V(s_{t+1})``, TorchRL's signature.

    ``done`` is TorchRL's deprecated alias of ``terminated``.

    Example:
        >>> td0_return_estimate(0.5, torch.ones(2, 1), torch.ones(2, 1), torch.tensor([[False], [True]]))
        tensor([[1.5000],
                [1.0000]])
    """
    if terminated is None:
        if done is None:
            raise TypeError("td0_return_estimate needs terminated")
        warnings.warn("done for td0_return_estimate is deprecated. Pass ``terminated`` instead.", stacklevel=2)
        terminated = done
    _check_shapes(next_state_value, reward, terminated)
    return reward + torch.where(terminated.bool(), 0, gamma * next_state_value)


def td0_advantage_estimate(
    gamma: float | Tensor,
    state_value: Tensor,
    next_state_value: Tensor,
    reward: Tensor,
    done: Tensor,
    terminated: Tensor | None = None,
) -> Tensor:
    """TD(0) advantage: :func:`td0_return_estimate` minus ``state_value``, TorchRL's signature.

    Example:
        >>> td0_advantage_estimate(0.5, torch.ones(1, 1), torch.ones(1, 1), torch.ones(1, 1), torch.zeros(1, 1, dtype=torch.bool))
        tensor([[0.5000]])
    """
    if terminated is None:
        terminated = done
    _check_shapes(state_value, next_state_value, reward, done, terminated)
    return td0_return_estimate(gamma, next_state_value, reward, terminated) - state_value


def _td1_steps(gamma, next_state_value, reward, ends, terminated):
    """TD(1) as ``x_t = b_t + a_t x_{t+1}``: TorchRL's ``r + gamma (1 - term) ((1 - trunc) G' + trunc V')``."""
    terminated = terminated.bool()
    decay = torch.where(ends | terminated, 0, _coefficient(gamma, next_state_value))
    return decay, reward + torch.where(ends & ~terminated, gamma * next_state_value, 0)


def td1_return_estimate(
    gamma: float | Tensor,
    next_state_value: Tensor,
    reward: Tensor,
    done: Tensor,
    terminated: Tensor | None = None,
    rolling_gamma: bool | None = None,
    *,
    time_dim: int = -2,
) -> Tensor:
    """TD(1) return (the discounted Monte-Carlo return, bootstrapped), TorchRL's signature.

    ``G_t = r_t + gamma_t * G_{t+1}`` inside a trajectory; a termination adds nothing
    after ``r_t``, a truncation and the batch's unfinished last step add
    ``gamma_t * V(s_{t+1})``. ``rolling_gamma`` as TorchRL: ``True`` (default) ties each
    entry of a per-step ``gamma`` to its own transition, ``False`` discounts the whole
    return of step ``k`` with ``gamma_k``; like TorchRL's, that variant does not
    bootstrap the batch's unfinished last step.

    Example:
        >>> reward, next_value = torch.ones(1, 3, 1), torch.full((1, 3, 1), 10.0)
        >>> done = torch.tensor([False, True, False]).view(1, 3, 1)
        >>> td1_return_estimate(0.5, next_value, reward, done).squeeze(-1)  # 2nd step terminates
        tensor([[1.5000, 1.0000, 6.0000]])
    """
    if terminated is None:
        terminated = done
    _check_shapes(next_state_value, reward, done, terminated)
    dim = _time_axis(time_dim, reward)
    if _resolve_rolling_gamma(rolling_gamma, _per_step(gamma, done), "gamma"):
        a, b = _td1_steps(gamma, next_state_value, reward, _with_last_step(done, dim), terminated)
        return reverse_linear_scan(a, b, time_dim=dim)
    return _scan_per_start(_td1_steps, (gamma,), (next_state_value, reward, done.bool(), terminated), dim)


def td1_advantage_estimate(
    gamma: float | Tensor,
    state_value: Tensor,
    next_state_value: Tensor,
    reward: Tensor,
    done: Tensor,
    terminated: Tensor | None = None,
    rolling_gamma: bool | None = None,
    time_dim: int = -2,
) -> Tensor:
    """TD(1) advantage: :func:`td1_return_estimate` minus ``state_value``, TorchRL's signature.

    Example:
        >>> v = torch.zeros(1, 2, 1)
        >>> td1_advantage_estimate(0.5, v, v, torch.ones(1, 2, 1), torch.zeros(1, 2, 1, dtype=torch.bool)).squeeze(-1)
        tensor([[1.5000, 1.0000]])
    """
    if terminated is None:
        terminated = done
    _check_shapes(state_value, next_state_value, reward, done, terminated)
    returns = td1_return_estimate(gamma, next_state_value, reward, done, terminated, rolling_gamma, time_dim=time_dim)
    return returns - state_value


def _td_lambda_steps(gamma, lmbda, next_value, reward, ends):
    """TD(lambda) as ``x_t = b_t + a_t x_{t+1}``: TorchRL's
    ``r + gamma ((1 - lmbda) V' + lmbda (G' if not done else V'))``."""
    carry = torch.where(ends, 0, _coefficient(lmbda, next_value))
    return gamma * carry, reward + gamma * next_value * (1 - carry)


def td_lambda_return_estimate(
    gamma: float | Tensor,
    lmbda: float | Tensor,
    next_state_value: Tensor,
    reward: Tensor,
    done: Tensor,
    terminated: Tensor | None = None,
    rolling_gamma: bool | None = None,
    *,
    time_dim: int = -2,
) -> Tensor:
    """TD(lambda) return, TorchRL's signature.

    ``G_t = r_t + gamma * ((1 - lmbda) V(s_{t+1}) + lmbda G_{t+1})`` inside a trajectory,
    ``G_{t+1}`` replaced by ``V(s_{t+1})`` at a truncation and at the batch's last step,
    ``V(s_{t+1}) = 0`` after a termination. ``rolling_gamma`` as in
    :func:`td1_return_estimate` (``False`` needs a per-step ``gamma`` or ``lmbda``).

    Example:
        >>> reward, next_value = torch.ones(1, 2, 1), torch.tensor([2.0, 4.0]).view(1, 2, 1)
        >>> done = torch.zeros(1, 2, 1, dtype=torch.bool)
        >>> td_lambda_return_estimate(0.5, 0.5, next_value, reward, done).squeeze(-1)  # 1 + 0.5 (0.5 * 2 + 0.5 * 3)
        tensor([[2.2500, 3.0000]])
    """
    if terminated is None:
        terminated = done
    _check_shapes(next_state_value, reward, done, terminated)
    dim = _time_axis(time_dim, reward)
    next_value = torch.where(terminated.bool(), 0, next_state_value)
    ends = _with_last_step(done, dim)
    time_varying = _per_step(gamma, done) or _per_step(lmbda, done)
    if _resolve_rolling_gamma(rolling_gamma, time_varying, "gamma or lambda"):
        return reverse_linear_scan(*_td_lambda_steps(gamma, lmbda, next_value, reward, ends), time_dim=dim)
    return _scan_per_start(_td_lambda_steps, (gamma, lmbda), (next_value, reward, ends), dim)


def td_lambda_advantage_estimate(
    gamma: float | Tensor,
    lmbda: float | Tensor,
    state_value: Tensor,
    next_state_value: Tensor,
    reward: Tensor,
    done: Tensor,
    terminated: Tensor | None = None,
    rolling_gamma: bool | None = None,
    time_dim: int = -2,
) -> Tensor:
    """TD(lambda) advantage: :func:`td_lambda_return_estimate` minus ``state_value``, TorchRL's signature.

    Example:
        >>> v = torch.zeros(1, 2, 1)
        >>> td_lambda_advantage_estimate(0.5, 0.5, v, v, torch.ones(1, 2, 1), torch.zeros(1, 2, 1, dtype=torch.bool)).squeeze(-1)
        tensor([[1.2500, 1.0000]])
    """
    if terminated is None:
        terminated = done
    _check_shapes(state_value, next_state_value, reward, done, terminated)
    returns = td_lambda_return_estimate(
        gamma, lmbda, next_state_value, reward, done, terminated, rolling_gamma, time_dim=time_dim
    )
    return returns - state_value


def nstep_return_estimate(
    gamma: float | Tensor,
    n: int,
    next_state_value: Tensor,
    reward: Tensor,
    done: Tensor,
    terminated: Tensor | None = None,
    *,
    time_dim: int = -2,
) -> Tensor:
    """n-step return ``sum_{k<n} gamma^k r_{t+k} + gamma^n V(s_{t+n})``.

    A window that reaches the end of its trajectory stops there: after a termination
    nothing is added, after a truncation or the batch's unfinished last step
    ``gamma^(k+1) V(s')`` of that step is, as in TorchRL's TD rules. ``n = 1`` is
    :func:`td0_return_estimate`, ``n >= T`` is :func:`td1_return_estimate`. A per-step
    ``gamma`` discounts each transition with its own entry. ``O(log n)`` vectorised steps.

    Example:
        >>> reward, next_value = torch.ones(1, 4, 1), torch.full((1, 4, 1), 8.0)
        >>> done = torch.zeros(1, 4, 1, dtype=torch.bool)
        >>> nstep_return_estimate(0.5, 2, next_value, reward, done).squeeze(-1)  # 1 + 0.5 + 0.25 * 8
        tensor([[3.5000, 3.5000, 3.5000, 5.0000]])
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if terminated is None:
        terminated = done
    _check_shapes(next_state_value, reward, done, terminated)
    dim = _time_axis(time_dim, reward)
    next_state_value = torch.where(terminated.bool(), 0, next_state_value)  # never read after a termination
    a, b = _td1_steps(gamma, next_state_value, reward, _with_last_step(done, dim), terminated)
    window_discount, window_return = _compose_windows(a, b, n, dim)
    # windows that end no trajectory bootstrap from V(s_{t+n}), the next value of step t+n-1
    return window_return + window_discount * _shift_back(next_state_value, n - 1, dim)


def nstep_advantage_estimate(
    gamma: float | Tensor,
    n: int,
    state_value: Tensor,
    next_state_value: Tensor,
    reward: Tensor,
    done: Tensor,
    terminated: Tensor | None = None,
    *,
    time_dim: int = -2,
) -> Tensor:
    """n-step advantage: :func:`nstep_return_estimate` minus ``state_value``.

    Example:
        >>> v = torch.zeros(1, 3, 1)
        >>> nstep_advantage_estimate(0.5, 2, v, v, torch.ones(1, 3, 1), torch.zeros(1, 3, 1, dtype=torch.bool)).squeeze(-1)
        tensor([[1.5000, 1.5000, 1.0000]])
    """
    if terminated is None:
        terminated = done
    _check_shapes(state_value, next_state_value, reward, done, terminated)
    return nstep_return_estimate(gamma, n, next_state_value, reward, done, terminated, time_dim=time_dim) - state_value


# TorchRL's vectorized functions, by the names and signatures TorchRL gives them. They are the same
# scans as the plain names (every estimator above is already vectorized over time), with TorchRL's
# vectorized refusal: a time-dependent gamma or lambda with ``rolling_gamma=False``, which the
# plain names compute, raises NotImplementedError there as TorchRL's vec_td_lambda_* does
vec_generalized_advantage_estimate = generalized_advantage_estimate


def _is_scalar(x) -> bool:
    return not isinstance(x, Tensor) or x.numel() == 1


def _refuse_like_torchrls_vec(gamma, lmbda, done: Tensor, terminated: Tensor | None, rolling_gamma: bool | None) -> None:
    if rolling_gamma is not False or (_is_scalar(gamma) and _is_scalar(lmbda)):
        return
    terminated = done if terminated is None else terminated
    if not bool(terminated[..., 1:, :][terminated[..., :-1, :]].all()):
        raise NotImplementedError(
            "When using rolling_gamma=False and vectorized TD(lambda) with time-dependent gamma, make sure that "
            "consecutive trajectories are separated as different batch items: use td_lambda_return_estimate "
            "(which computes it) or split your trajectories."
        )
    raise NotImplementedError(
        "The vectorized version of TD(lambda) with rolling_gamma=False is not available (TorchRL's rule): "
        "use td_lambda_return_estimate / td1_return_estimate, which compute it."
    )


def _vectorized(estimate: Callable[..., Tensor], *, positional_time_dim: bool = False) -> Callable[..., Tensor]:
    """``estimate`` under TorchRL's vectorized name: its signature (TorchRL's ``vec_td1_return_estimate``
    takes ``time_dim`` by position too) and TorchRL's vectorized refusal (:func:`_refuse_like_torchrls_vec`)."""
    signature = inspect.signature(estimate)
    if positional_time_dim:
        parameters = [
            p.replace(kind=inspect.Parameter.POSITIONAL_OR_KEYWORD) if p.name == "time_dim" else p
            for p in signature.parameters.values()
        ]
        signature = signature.replace(parameters=parameters)

    @functools.wraps(estimate)
    def vectorized(*args, **kwargs) -> Tensor:
        arguments = signature.bind(*args, **kwargs).arguments
        _refuse_like_torchrls_vec(
            arguments["gamma"],
            arguments.get("lmbda", 1),
            arguments["done"],
            arguments.get("terminated"),
            arguments.get("rolling_gamma"),
        )
        return estimate(**arguments)

    vectorized.__name__ = vectorized.__qualname__ = f"vec_{estimate.__name__}"
    vectorized.__doc__ = f":func:`{estimate.__name__}` under TorchRL's vectorized name, signature and refusal."
    vectorized.__signature__ = signature  # type: ignore[attr-defined]
    return vectorized


vec_td_lambda_return_estimate = _vectorized(td_lambda_return_estimate)
vec_td_lambda_advantage_estimate = _vectorized(td_lambda_advantage_estimate)
vec_td1_return_estimate = _vectorized(td1_return_estimate, positional_time_dim=True)
vec_td1_advantage_estimate = _vectorized(td1_advantage_estimate)

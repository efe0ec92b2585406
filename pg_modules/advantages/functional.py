"""Pure tensor functions for Monte-Carlo returns (no TensorDict, no modules).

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

import torch
from torch import Tensor

__all__ = ["segment_ends", "bootstrap_steps", "discounted_return", "masked_mean", "standardize"]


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
    """
    if reward.shape != done.shape:
        raise ValueError(f"reward and done must share a shape, got {tuple(reward.shape)} and {tuple(done.shape)}")
    if terminated is None:
        terminated = done
    kwargs = dict(reset_on_reward=reset_on_reward, valid=valid, time_dim=time_dim)
    ends_t = segment_ends(reward, done, **kwargs).movedim(time_dim, 0)
    r = reward.movedim(time_dim, 0)
    if valid is not None:
        r = torch.where(valid.bool().expand_as(reward).movedim(time_dim, 0), r, torch.zeros_like(r))
    if next_value is not None:
        needs = bootstrap_steps(reward, done, terminated, **kwargs).movedim(time_dim, 0)
        boot = torch.where(needs, next_value.movedim(time_dim, 0).to(r.dtype), torch.zeros_like(r))
    else:
        boot = torch.zeros_like(r)

    gamma = torch.as_tensor(gamma, dtype=r.dtype, device=r.device)
    returns = torch.empty_like(r)
    running = torch.zeros_like(r[0])
    for t in range(r.shape[0] - 1, -1, -1):
        running = r[t] + gamma * torch.where(ends_t[t], boot[t], running)
        returns[t] = running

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

"""Score-function gradients of batches of episodes, and their statistics against a reference.

Example (the math of the table, on made-up batch gradients):
    >>> grads = torch.tensor([[1.0, 0.0], [3.0, 2.0]])
    >>> stats = gradient_statistics(grads, reference=torch.tensor([1.0, 0.0]))
    >>> stats["total_variance"], round(stats["cosine"], 4), round(stats["mean_norm"], 4)
    (4.0, 0.8944, 2.2361)
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict
from torch import Tensor

from pg_modules.app.diagnostics.episodes import Episodes

__all__ = ["log_prob", "batch_gradients", "gradient_statistics", "reference_gradient"]


def log_prob(actor, observation: Tensor, action: Tensor) -> Tensor:
    """``log pi(a_t|s_t)`` of every step, ``[T]``, differentiable in the actor's parameters.

    Example:
        >>> from torchrl.data import Categorical
        >>> from pg_modules.modules import categorical_actor
        >>> actor = categorical_actor(torch.nn.Linear(1, 2), Categorical(2))
        >>> log_prob(actor, torch.ones(3, 1), torch.tensor([0, 1, 0])).shape
        torch.Size([3])
    """
    in_key = actor.in_keys[0]
    td = TensorDict({in_key: observation, "action": action}, batch_size=[observation.shape[0]])
    out = actor.get_dist(td).log_prob(action)
    return out.reshape(observation.shape[0], -1).sum(-1)


def batch_gradients(actor, pool: Episodes, weights: Tensor, group: int) -> Tensor:
    """Per batch of episodes and per choice, the gradient of ``sum_t log pi(a_t|s_t) w_t / episodes``.

    Args:
        actor: the stochastic policy.
        pool: the episodes, cut into consecutive groups of ``group`` (a last short group included).
        weights: ``[C, T]``, a row per choice (:func:`~pg_modules.app.diagnostics.weights.choice_weights`).
        group: episodes per batch.

    Returns:
        ``[C, B, P]``: the estimates of the objective's gradient (ascent direction) in the actor's
        ``P`` parameters, flattened in ``actor.parameters()`` order.

    Example:
        >>> from torchrl.data import Categorical
        >>> from pg_modules.modules import categorical_actor
        >>> actor = categorical_actor(torch.nn.Linear(1, 2), Categorical(2))
        >>> pool = Episodes(torch.ones(4, 1), torch.ones(4, 1), torch.tensor([0, 1, 0, 0]), torch.ones(4),
        ...                 torch.tensor([0, 1, 0, 1]).bool(), torch.ones(4).bool(), torch.tensor([2, 2]))
        >>> batch_gradients(actor, pool, torch.ones(2, 4), group=1).shape  # 2 choices, 2 batches, 2 + 2 parameters
        torch.Size([2, 2, 4])
    """
    params = [p for p in actor.parameters() if p.requires_grad]
    ends = torch.cumsum(pool.lengths, 0).tolist()
    out = []
    for first in range(0, len(pool), group):
        last = min(first + group, len(pool))
        lo, hi = (ends[first - 1] if first else 0), ends[last - 1]
        logp = log_prob(actor, pool.observation[lo:hi], pool.action[lo:hi])
        grads = torch.autograd.grad(
            logp, params, grad_outputs=(weights[:, lo:hi] / (last - first)).to(logp.dtype), is_grads_batched=True
        )
        out.append(torch.cat([g.reshape(weights.shape[0], -1) for g in grads], 1))
    return torch.stack(out, 1).detach()


def gradient_statistics(grads: Tensor, reference: Tensor) -> dict:
    """Statistics of ``B`` gradient estimates against a reference, in float64.

    Args:
        grads: ``[B, P]``.
        reference: ``[P]``.

    Returns:
        ``total_variance`` (the trace of their covariance: per-coordinate variance over the batches
        with ``correction=1``, summed), ``mean_norm`` (``|mean|``), ``cosine`` (of the mean against
        ``reference``) and ``noise_to_signal`` (``total_variance / |mean|^2``).

    Example:
        >>> stats = gradient_statistics(torch.tensor([[0.0, 1.0], [2.0, 1.0]]), torch.tensor([0.0, 1.0]))
        >>> stats["total_variance"], round(stats["cosine"], 4), round(stats["noise_to_signal"], 6)
        (2.0, 0.7071, 1.0)
    """
    grads, reference = grads.double(), reference.double()
    mean = grads.mean(0)
    total_variance = float(grads.var(0, correction=1).sum())
    mean_norm = float(mean.norm())
    cosine = float(torch.nn.functional.cosine_similarity(mean, reference, dim=0, eps=1e-30))
    return {
        "total_variance": total_variance,
        "mean_norm": mean_norm,
        "cosine": cosine,
        "noise_to_signal": total_variance / mean_norm**2 if mean_norm > 0 else math.inf,
    }


def reference_gradient(actor, pool: Episodes, weights: Tensor, chunks: int) -> tuple[Tensor, float, float]:
    """The mean gradient of ``pool``'s episodes, with its noise, from ``chunks`` chunk means.

    Args:
        actor: the stochastic policy.
        pool: the reference episodes.
        weights: ``[1, T]``, the reference choice's weights.
        chunks: the number of chunks (>= 2).

    Returns:
        ``(reference, rse, split_cosine)``: the mean gradient ``[P]`` (float64), its relative standard
        error, and the cosine between the means of its two halves (what noise alone leaves of a perfect
        agreement).

    Example:
        >>> from torchrl.data import Categorical
        >>> from pg_modules.modules import categorical_actor
        >>> actor = categorical_actor(torch.nn.Linear(1, 2), Categorical(2))
        >>> pool = Episodes(torch.randn(4, 1), torch.ones(4, 1), torch.tensor([0, 1, 0, 1]), torch.ones(4),
        ...                 torch.ones(4).bool(), torch.ones(4).bool(), torch.ones(4, dtype=torch.long))
        >>> reference, rse, split = reference_gradient(actor, pool, torch.ones(1, 4), chunks=2)
        >>> reference.shape, reference.dtype
        (torch.Size([4]), torch.float64)
    """
    n_ref = len(pool)
    chunk = math.ceil(n_ref / chunks)
    ref_grads = batch_gradients(actor, pool, weights, chunk)[0].double()  # chunk means
    sizes = torch.tensor([min(chunk, n_ref - k) for k in range(0, n_ref, chunk)], dtype=torch.float64)
    reference = (ref_grads * sizes[:, None]).sum(0) / n_ref
    # per-episode variance from the chunk means (Var(chunk mean) = sigma^2 / size), then of the mean
    episode_var = float((sizes[:, None] * (ref_grads - reference) ** 2).sum() / (len(sizes) - 1))
    rse = math.sqrt(episode_var / n_ref) / float(reference.norm())
    half = len(sizes) // 2
    halves = [(ref_grads[part] * sizes[part, None]).sum(0) for part in (slice(0, half), slice(half, None))]
    split_cosine = float(torch.nn.functional.cosine_similarity(halves[0], halves[1], dim=0, eps=1e-30))
    return reference, rse, split_cosine

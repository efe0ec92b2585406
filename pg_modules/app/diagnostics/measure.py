"""Every statistic of one policy snapshot: collect, fit ``V(s)``, weight, differentiate, compare."""

from __future__ import annotations

import math
import time

import torch
from omegaconf import DictConfig

from pg_modules.app.builders.modules import build_critic
from pg_modules.app.diagnostics.critic import critic_value, fit_value, value_r2
from pg_modules.app.diagnostics.episodes import collect_episodes
from pg_modules.app.diagnostics.gradients import batch_gradients, gradient_statistics, reference_gradient
from pg_modules.app.diagnostics.weights import choice_weights, choices

__all__ = ["diagnose"]


def diagnose(cfg: DictConfig, actor, env, *, critic=None, seed: int = 0, log=print) -> dict:
    """Every statistic of one policy snapshot.

    Args:
        cfg: the diagnostics config (its ``diagnostics`` block sizes the work).
        actor: the snapshot's stochastic policy.
        env: the batched env to collect on.
        critic: with ``diagnostics.critic=checkpoint``, the snapshot's trained ``V(s)`` (else one is
            built with :func:`~pg_modules.app.builders.modules.build_critic` and fitted,
            :func:`~pg_modules.app.diagnostics.critic.fit_value`).
        seed: of the collection and the fit.
        log: prints the progress lines.

    Returns:
        ``{"rows": [...], "info": {...}}``: each row holds the choice, the
        :func:`~pg_modules.app.diagnostics.gradients.gradient_statistics` and ``relative_variance``
        (against the total-return row); ``info`` the counts, the critic's fit, the reference's noise
        and the timings.
    """
    d = cfg.diagnostics
    gamma = float(cfg.algo.gamma if d.gamma is None else d.gamma)
    lambdas = [float(lam) for lam in d.lambdas]
    rows = choices(lambdas, d.nstep)
    needs_fit = critic is None
    n_batch, n_ref, n_critic = d.batches * d.episodes_per_batch, d.reference_episodes, d.critic_episodes if needs_fit else 0
    timings = {}

    start = time.perf_counter()
    torch.manual_seed(seed)
    env.set_seed(seed)
    pool = collect_episodes(env, actor, n_batch + n_ref + n_critic)
    # round-robin order: batches, reference and critic episodes each take every env's episodes alike
    index = torch.arange(len(pool))
    batch_pool, ref_pool = pool.select(index[:n_batch]), pool.select(index[n_batch : n_batch + n_ref])
    critic_pool = pool.select(index[n_batch + n_ref :]) if needs_fit else None
    timings["collect_s"] = time.perf_counter() - start
    log(
        f"  collected {len(pool)} episodes, {int(pool.lengths.sum())} steps "
        f"(mean length {float(pool.lengths.float().mean()):.1f}) in {timings['collect_s']:.1f} s"
    )

    start = time.perf_counter()
    if critic_pool is not None:  # no critic given: fit one
        critic = build_critic(cfg.network, env.observation_spec, action_spec=env.action_spec)
        value, r2 = fit_value(critic, critic_pool, gamma, steps=d.critic_steps, lr=d.critic_lr, seed=seed)
        critic_source = f"fitted on {n_critic} episodes ({d.critic_steps} Adam steps)"
    else:
        value = critic_value(critic)
        r2 = value_r2(value, ref_pool, gamma)
        critic_source = "the checkpoint's critic"
    timings["critic_s"] = time.perf_counter() - start
    log(f"  V(s): {critic_source}, R^2 {r2:.3f} on held-out discounted returns ({timings['critic_s']:.1f} s)")

    start = time.perf_counter()
    weights = choice_weights(
        batch_pool, rows, gamma=gamma, lambdas=lambdas, nstep=d.nstep, value=value, batch_episodes=d.episodes_per_batch
    )
    grads = batch_gradients(actor, batch_pool, weights, d.episodes_per_batch)  # [C, B, P]
    ref_weights = choice_weights(ref_pool, [rows[1]], gamma=gamma, lambdas=[], nstep=1)  # undiscounted reward-to-go
    reference, reference_rse, reference_split_cosine = reference_gradient(actor, ref_pool, ref_weights, d.reference_chunks)
    timings["gradients_s"] = time.perf_counter() - start

    stats = [{"choice": row, **gradient_statistics(grads[c], reference)} for c, row in enumerate(rows)]
    base = stats[0]["total_variance"]
    for s in stats:
        s["relative_variance"] = s["total_variance"] / base if base > 0 else math.nan
    info = {
        "episodes": len(pool),
        "batch_episodes": n_batch,
        "reference_episodes": n_ref,
        "critic_episodes": n_critic,
        "steps": int(pool.lengths.sum()),
        "mean_length": float(pool.lengths.float().mean()),
        "mean_return": float(batch_pool.reward.sum() / len(batch_pool)),
        "gamma": gamma,
        "parameters": int(grads.shape[-1]),
        "critic": critic_source,
        "critic_r2": r2,
        "reference_norm": float(reference.norm()),
        "reference_rse": reference_rse,
        "reference_split_cosine": reference_split_cosine,
        "timings": timings,
    }
    return {"rows": stats, "info": info}

"""Gradient-variance diagnostics: how much does each advantage choice reduce the variance of
the policy-gradient estimate, and what does it cost in bias?

``python -m pg_modules.app.diagnostics env=cartpole [diagnostics.checkpoint=<train.py run folder>]``
(Hydra, ``conf/diagnostics.yaml`` on top of the whole train config: ``env=``, ``network=``,
``head=``, ``algo=``, ``seed=`` work as for ``train.py``). For a fixed policy snapshot (the
fresh policy initialised from ``seed``, and a checkpoint's when one is given) it

1. collects whole episodes with the snapshot's stochastic policy (no training; each of
   ``diagnostics.num_envs`` envs runs a fixed number of episodes back to back, so that no
   episode length is favoured), split into ``batches`` independent batches of
   ``episodes_per_batch`` episodes, ``reference_episodes`` for the reference gradient and,
   for ``critic=fit``, ``critic_episodes`` to fit ``V(s)`` on;
2. gives every step a weight ``w_t`` per choice (:data:`CHOICES`), computed by our own pure
   functions of :mod:`pg_modules.advantages.functional` on the concatenated episodes;
3. takes, per batch and choice, the gradient of the objective
   ``g = sum_t grad log pi(a_t|s_t) w_t / episodes`` (autograd: one batched backward per batch
   for all choices);
4. reports per choice the total variance of ``g`` over the batches (the trace of its
   covariance, ``correction=1``), that variance relative to the total-return estimator's, the
   noise-to-signal ratio ``trace(Cov) / |mean g|^2`` (scale-free: discounting shrinks the
   weights), the cosine between the mean of ``g`` and the reference gradient, and ``|mean g|``
   (the table's "norm of mean grad").

The reference gradient is the mean of the undiscounted reward-to-go estimator over
``reference_episodes`` separate episodes: unbiased for the gradient of the undiscounted
objective ``J = E[sum_t r_t]``, which the total return and reward-to-go estimate without bias
too; discounting, the batch-mean baseline (it includes the episode's own return) and
bootstrapping from a learned ``V`` are biased for it, and their cosine shows by how much.
A cosine below 1 is also noise: the reference's relative standard error and the cosine between
its two halves are reported (in the plot, a dashed line).

Outputs (``diagnostics.out``, default the Hydra run folder): ``gradient_variance.md`` (the
tables, one per snapshot, and the settings), ``gradient_variance.csv`` and
``gradient_variance.png`` (log-scale variance bars and cosine bars per snapshot); the tables
are printed too. Bad ``diagnostics`` values stop before anything is built, with one line on
stderr naming the field, exit status 2.

Example (the math of the table, on made-up batch gradients):
    >>> grads = torch.tensor([[1.0, 0.0], [3.0, 2.0]])
    >>> stats = gradient_statistics(grads, reference=torch.tensor([1.0, 0.0]))
    >>> stats["total_variance"], round(stats["cosine"], 4), round(stats["mean_norm"], 4)
    (4.0, 0.8944, 2.2361)
"""

from __future__ import annotations

import csv
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import torch
from omegaconf import DictConfig, ListConfig, OmegaConf, open_dict
from torch import Tensor

from pg_modules.advantages.functional import (
    discounted_return,
    generalized_advantage_estimate,
    masked_mean,
    nstep_advantage_estimate,
    td0_advantage_estimate,
)
from pg_modules.app.algorithms.factory import OFF_POLICY_ALGOS
from pg_modules.app.config import CONF_DIR, ConfigError, check_bool, check_choice, check_int, check_range, validate

__all__ = [
    "CHOICES",
    "CRITIC_SOURCES",
    "Choice",
    "Episodes",
    "choices",
    "validate_diagnostics",
    "checkpoint_file",
    "collect_episodes",
    "choice_weights",
    "batch_gradients",
    "gradient_statistics",
    "fit_value",
    "diagnose",
    "fresh_snapshot",
    "load_snapshot",
    "run",
    "markdown_table",
    "main",
]

CRITIC_SOURCES = ("fit", "checkpoint")
OUT_NAME = "gradient_variance"


@dataclass(frozen=True)
class Choice:
    """One way of weighting ``grad log pi(a_t|s_t)``: ``key`` (CSV), ``label`` (table),
    ``family`` (``"mc"``: Monte-Carlo weights, ``"baseline"``: a return minus a baseline,
    ``"bootstrap"``: bootstrapped from a learned ``V``) and whether it is unbiased for the
    gradient of the undiscounted objective."""

    key: str
    label: str
    family: str
    unbiased: bool


def choices(lambdas=(0.9, 0.95, 0.99), nstep: int = 5) -> list[Choice]:
    """The rows of the table, in order, for the GAE ``lambdas`` and the ``nstep`` of a run.

    Example:
        >>> [c.key for c in choices(lambdas=[0.9], nstep=3)]  # doctest: +NORMALIZE_WHITESPACE
        ['total_return', 'reward_to_go', 'discounted_rtg', 'batch_mean_baseline', 'value_baseline',
         'td0', 'nstep_3', 'gae_0.9']
    """
    rows = [
        Choice("total_return", "total return G (gamma 1)", "mc", True),
        Choice("reward_to_go", "reward-to-go G_t (gamma 1)", "mc", True),
        Choice("discounted_rtg", "discounted reward-to-go G_t^gamma", "mc", False),
        Choice("batch_mean_baseline", "G_t^gamma - batch mean", "baseline", False),
        Choice("value_baseline", "G_t^gamma - V(s_t)", "baseline", False),
        Choice("td0", "TD(0): r + gamma V(s') - V(s)", "bootstrap", False),
        Choice(f"nstep_{nstep}", f"{nstep}-step advantage", "bootstrap", False),
    ]
    rows += [Choice(f"gae_{float(lam):g}", f"GAE lambda {float(lam):g}", "bootstrap", False) for lam in lambdas]
    return rows


#: the rows of the default config (``lambdas: [0.9, 0.95, 0.99]``, ``nstep: 5``)
CHOICES = choices()


# ----------------------------------------------------------------------------- config
def validate_diagnostics(cfg: DictConfig) -> None:
    """Raise :class:`~pg_modules.app.config.ConfigError` (one line naming the field) on a bad
    ``diagnostics`` value; nothing is built or read but the checkpoint file's existence.

    Example:
        >>> cfg = OmegaConf.create({"diagnostics": {"batches": 0}})
        >>> try:
        ...     validate_diagnostics(cfg)
        ... except ConfigError as error:
        ...     print(error)
        diagnostics.batches = 0: must be an integer >= 2
    """
    d = "diagnostics"
    check_int(cfg, f"{d}.batches", 2)
    check_int(cfg, f"{d}.episodes_per_batch", 1)
    check_int(cfg, f"{d}.reference_episodes", 2)
    check_int(cfg, f"{d}.reference_chunks", 2)
    if cfg.diagnostics.reference_chunks > cfg.diagnostics.reference_episodes:
        raise ConfigError(
            f"{d}.reference_chunks = {cfg.diagnostics.reference_chunks}: must be at most "
            f"{d}.reference_episodes = {cfg.diagnostics.reference_episodes}"
        )
    check_range(cfg, f"{d}.gamma", 0.0, 1.0, optional=True)
    lambdas = cfg.diagnostics.lambdas
    if not isinstance(lambdas, (list, ListConfig)) or not all(
        isinstance(lam, (int, float)) and not isinstance(lam, bool) and 0.0 <= lam <= 1.0 for lam in lambdas
    ):
        raise ConfigError(f"{d}.lambdas = {_plain(lambdas)!r}: must be a list of numbers in [0, 1], e.g. [0.9, 0.95]")
    if len({float(lam) for lam in lambdas}) != len(lambdas):
        raise ConfigError(f"{d}.lambdas = {_plain(lambdas)!r}: must not repeat a lambda")
    check_int(cfg, f"{d}.nstep", 1)
    check_choice(cfg, f"{d}.critic", CRITIC_SOURCES)
    check_int(cfg, f"{d}.critic_episodes", 2)
    check_int(cfg, f"{d}.critic_steps", 0)
    check_range(cfg, f"{d}.critic_lr", 0.0, low_open=True)
    if cfg.diagnostics.num_envs is not None:
        check_int(cfg, f"{d}.num_envs", 1)
    check_bool(cfg, f"{d}.fresh")
    out = cfg.diagnostics.out
    if out is not None and (not isinstance(out, str) or not out):
        raise ConfigError(f"{d}.out = {out!r}: must be a folder path or null")
    checkpoint = cfg.diagnostics.checkpoint
    if checkpoint is None:
        if cfg.diagnostics.critic == "checkpoint":
            raise ConfigError(f"{d}.critic = 'checkpoint': needs {d}.checkpoint (a run folder whose model has a V critic)")
        if not cfg.diagnostics.fresh:
            raise ConfigError(f"{d}.fresh = false: needs {d}.checkpoint, or there is no snapshot to diagnose")
    else:
        checkpoint_file(checkpoint)


def checkpoint_file(checkpoint) -> Path:
    """The checkpoint file of ``diagnostics.checkpoint`` (a ``checkpoint.pt`` or a run folder
    holding one), else :class:`~pg_modules.app.config.ConfigError`. Unlike ``resume=``'s lookup it
    never searches around a missing path (whose parent may be ``/``).

    Example:
        >>> try:
        ...     checkpoint_file("/nonexistent/run")
        ... except ConfigError as error:
        ...     print(error)
        diagnostics.checkpoint = '/nonexistent/run': no such file or folder
    """
    from pg_modules.app.trainers.common import CHECKPOINT_NAME

    field = "diagnostics.checkpoint"
    if not isinstance(checkpoint, str) or not checkpoint:
        raise ConfigError(f"{field} = {checkpoint!r}: must be a train.py run folder or its {CHECKPOINT_NAME}, or null")
    path = Path(checkpoint).expanduser()
    if path.is_dir():
        if not (path / CHECKPOINT_NAME).is_file():
            raise ConfigError(f"{field} = {checkpoint!r}: the folder holds no {CHECKPOINT_NAME}")
        return path / CHECKPOINT_NAME
    if not path.is_file():
        raise ConfigError(f"{field} = {checkpoint!r}: no such file or folder")
    return path


def _plain(value):
    return OmegaConf.to_container(value) if isinstance(value, ListConfig) else value


def _check_snapshot_config(cfg: DictConfig, saved: dict) -> None:
    """The checkpoint's run must fit this config: same env, action space, network and head,
    and a stochastic policy (else :class:`ConfigError` naming ``diagnostics.checkpoint``)."""
    where = f"diagnostics.checkpoint = {cfg.diagnostics.checkpoint!r}"
    trained = saved.get("config")
    if not isinstance(trained, dict) or "algo" not in trained:
        raise ConfigError(f"{where}: not a train.py checkpoint (no config in it)")
    if trained["algo"]["name"] in OFF_POLICY_ALGOS:
        raise ConfigError(
            f"{where}: trained with algo={trained['algo']['name']}, a deterministic policy: "
            "the score-function gradient needs a stochastic one"
        )
    space = trained["env"].get("action_space")
    if space != cfg.env.action_space:
        raise ConfigError(
            f"{where}: trained on {trained['env'].get('id')} ({space} actions), this run asks for env={cfg.env.name} "
            f"({cfg.env.action_space} actions): pass the env the checkpoint was trained on"
        )
    for group, keys in (("env", ("id", "backend", "normalize_observations")), ("network", None), ("head", None)):
        mine = cast("dict[str, Any]", OmegaConf.to_container(cfg[group], resolve=True))  # a config group's: a dict
        theirs = dict(trained[group])
        for key in keys or sorted(set(mine) & set(theirs)):
            if key == "normalize_observations":  # absent means off
                mine.setdefault(key, False), theirs.setdefault(key, False)
            if mine.get(key) != theirs.get(key):
                raise ConfigError(
                    f"{where}: trained with {group}.{key}={theirs.get(key)!r}, this run has {group}.{key}={mine.get(key)!r}: "
                    f"pass the checkpoint's {group} settings"
                )
    if cfg.diagnostics.critic == "checkpoint":
        from pg_modules.app.algorithms.factory import critic_kind

        if critic_kind(OmegaConf.create(trained["algo"]), trained["env"]["action_space"]) != "state_value":
            raise ConfigError(
                f"diagnostics.critic = 'checkpoint': the checkpoint's algo={trained['algo']['name']} "
                f"(baseline {trained['algo'].get('baseline')!r}) has no V(s) critic: use diagnostics.critic=fit"
            )


# ----------------------------------------------------------------------------- episodes
@dataclass
class Episodes:
    """Whole episodes one after the other along the first dimension (``T`` steps in all).

    ``done`` marks each episode's last step (a termination or a truncation), ``terminated``
    the terminations; ``lengths`` the episodes' lengths, in order.
    """

    observation: Tensor
    next_observation: Tensor
    action: Tensor
    reward: Tensor
    done: Tensor
    terminated: Tensor
    lengths: Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.long))

    @property
    def starts(self) -> Tensor:
        return torch.cumsum(self.lengths, 0) - self.lengths

    def __len__(self) -> int:
        return len(self.lengths)

    def select(self, episodes) -> Episodes:
        """The episodes of index ``episodes`` (in that order), concatenated.

        Example:
            >>> ep = Episodes(*(torch.arange(5.0),) * 4, torch.tensor([0, 1, 0, 0, 1]).bool(),
            ...               torch.ones(5).bool(), lengths=torch.tensor([2, 3]))
            >>> ep.select([1, 0]).reward.tolist()
            [2.0, 3.0, 4.0, 0.0, 1.0]
        """
        episodes = torch.as_tensor(episodes, dtype=torch.long)
        starts, lengths = self.starts[episodes], self.lengths[episodes]
        new_starts = torch.cumsum(lengths, 0) - lengths  # where each episode begins in the selection
        steps = torch.arange(int(lengths.sum())) + torch.repeat_interleave(starts - new_starts, lengths)
        return Episodes(
            self.observation[steps],
            self.next_observation[steps],
            self.action[steps],
            self.reward[steps],
            self.done[steps],
            self.terminated[steps],
            lengths.clone(),
        )


@torch.no_grad()
def collect_episodes(env, actor, episodes: int) -> Episodes:
    """``episodes`` whole episodes of ``actor``'s stochastic policy on the batched ``env``.

    Each of the ``N`` sub-envs plays ``ceil(episodes / N)`` episodes back to back (the first
    ones, whatever their length: taking the episodes that finish first would favour short
    ones); they are kept round-robin (the k-th episode of every env, then the (k+1)-th) up to
    ``episodes``.

    Example:
        >>> from omegaconf import OmegaConf
        >>> from torchrl.data import Categorical, Unbounded
        >>> from pg_modules.app.builders.envs import make_env
        >>> from pg_modules.app.builders.modules import build_actor
        >>> env = make_env(OmegaConf.create({"backend": "gym", "id": "CartPole-v1", "num_envs": 2}), seed=0)
        >>> net = OmegaConf.create({"name": "mlp", "hidden": [8], "activation": "tanh"})
        >>> actor = build_actor(net, OmegaConf.create({"name": "categorical"}), env.observation_spec, env.action_spec)
        >>> pool = collect_episodes(env, actor, 3)
        >>> len(pool), int(pool.done.sum()), pool.observation.shape[0] == int(pool.lengths.sum())
        (3, 3, True)
    """
    from torchrl.envs import ExplorationType, set_exploration_type

    from pg_modules.modules.actors import collection_policy

    policy = collection_policy(actor)  # the trainer's sampler: the actor's own draws, leaner
    n_envs = int(env.batch_size[0]) if len(env.batch_size) else 1
    per_env = math.ceil(episodes / n_envs)
    steps: list[tuple[Tensor, ...]] = []
    finished = torch.zeros(n_envs, dtype=torch.long)
    td = env.reset()
    with set_exploration_type(ExplorationType.RANDOM):
        while bool((finished < per_env).any()):
            td = policy(td)
            td, next_td = env.step_and_maybe_reset(td)
            nxt = td.get("next")
            done = nxt.get("done").reshape(n_envs)
            steps.append(
                (
                    td.get("observation").clone(),
                    nxt.get("observation").clone(),
                    td.get("action").clone(),
                    nxt.get("reward").reshape(n_envs).clone(),
                    done.clone(),
                    nxt.get("terminated").reshape(n_envs).clone(),
                )
            )
            finished += done.long()
            td = next_td
    obs, next_obs, action, reward, done, terminated = (torch.stack(x, 1) for x in zip(*steps, strict=True))  # [N, S, ...]
    # every env's first per_env episodes, kept round-robin
    bounds = []
    for e in range(n_envs):
        ends = torch.nonzero(done[e]).flatten()[:per_env].tolist()
        bounds.append(list(zip([0] + [end + 1 for end in ends[:-1]], ends, strict=True)))
    order = [(e, *bounds[e][k]) for k in range(per_env) for e in range(n_envs)][:episodes]
    flat = [torch.arange(e * done.shape[1] + s, e * done.shape[1] + end + 1) for e, s, end in order]
    index = torch.cat(flat)

    def gather(x: Tensor) -> Tensor:
        return x.reshape(-1, *x.shape[2:])[index]

    return Episodes(
        gather(obs),
        gather(next_obs),
        gather(action),
        gather(reward).float(),
        gather(done).bool(),
        gather(terminated).bool(),
        torch.tensor([end - s + 1 for _, s, end in order], dtype=torch.long),
    )


# ----------------------------------------------------------------------------- weights
def _time_major(x: Tensor) -> Tensor:
    """``[T]`` -> ``[1, T, 1]``: the functional estimators' layout (time at ``-2``)."""
    return x.reshape(1, -1, 1)


def choice_weights(
    pool: Episodes,
    rows: list[Choice],
    *,
    gamma: float,
    lambdas,
    nstep: int,
    value=None,
    batch_episodes: int | None = None,
) -> Tensor:
    """Per-step weights ``[len(rows), T]`` of every choice on ``pool``'s episodes.

    ``value``: ``V``, a function of a ``[T, *obs]`` observation tensor returning ``[T]``
    (``None``: zero, for the choices that need none). ``batch_episodes``: the batch-mean
    baseline is the mean discounted reward-to-go over the steps of each consecutive group of
    that many episodes (default: the whole pool), as :class:`~pg_modules.advantages.MonteCarloReturn`'s
    ``batch_mean`` over a batch.

    Example:
        >>> pool = Episodes(torch.zeros(3, 1), torch.zeros(3, 1), torch.zeros(3), torch.ones(3),
        ...                 torch.tensor([False, True, True]), torch.tensor([False, True, True]), torch.tensor([2, 1]))
        >>> w = choice_weights(pool, choices(lambdas=[], nstep=1)[:4], gamma=0.5, lambdas=[], nstep=1)
        >>> w[:3].tolist()  # total return, reward-to-go, discounted reward-to-go
        [[2.0, 2.0, 1.0], [2.0, 1.0, 1.0], [1.5, 1.0, 1.0]]
        >>> [round(x, 3) for x in w[3].tolist()]  # minus the batch mean, 3.5 / 3
        [0.333, -0.167, -0.167]
    """
    r, done, term = _time_major(pool.reward), _time_major(pool.done), _time_major(pool.terminated)
    returns = {
        "total": discounted_return(r, done, 1.0, terminated=term, reward_to_go=False),
        "rtg": discounted_return(r, done, 1.0, terminated=term),
        "disc": discounted_return(r, done, gamma, terminated=term),
    }
    if value is None:
        v = v_next = torch.zeros_like(r)
    else:
        with torch.no_grad():
            v, v_next = _time_major(value(pool.observation)), _time_major(value(pool.next_observation))
    weights = []
    for row in rows:
        key = row.key
        if key == "total_return":
            w = returns["total"]
        elif key == "reward_to_go":
            w = returns["rtg"]
        elif key == "discounted_rtg":
            w = returns["disc"]
        elif key == "batch_mean_baseline":
            w = returns["disc"].clone()
            group = batch_episodes or len(pool)
            ends = torch.cumsum(pool.lengths, 0)
            for first in range(0, len(pool), group):
                lo = int(ends[first - 1]) if first else 0
                hi = int(ends[min(first + group, len(pool)) - 1])
                w[:, lo:hi] = w[:, lo:hi] - masked_mean(returns["disc"][:, lo:hi])
        elif key == "value_baseline":
            w = returns["disc"] - v
        elif key == "td0":
            w = td0_advantage_estimate(gamma, v, v_next, r, done, term)
        elif key.startswith("nstep_"):
            w = nstep_advantage_estimate(gamma, nstep, v, v_next, r, done, term)
        elif key.startswith("gae_"):
            w = generalized_advantage_estimate(gamma, float(key[4:]), v, v_next, r, done, term)[0]
        else:  # pragma: no cover - choices() makes only the keys above
            raise ValueError(f"unknown choice {key!r}")
        weights.append(w.reshape(-1))
    return torch.stack(weights)


# ----------------------------------------------------------------------------- gradients
def _log_prob(actor, observation: Tensor, action: Tensor) -> Tensor:
    """``log pi(a_t|s_t)`` of every step, ``[T]``, differentiable in the actor's parameters."""
    from tensordict import TensorDict

    in_key = actor.in_keys[0]
    td = TensorDict({in_key: observation, "action": action}, batch_size=[observation.shape[0]])
    log_prob = actor.get_dist(td).log_prob(action)
    return log_prob.reshape(observation.shape[0], -1).sum(-1)


def batch_gradients(actor, pool: Episodes, weights: Tensor, group: int) -> Tensor:
    """``[C, B, P]``: per consecutive group of ``group`` episodes of ``pool`` (``B`` of them,
    a last short group included) and per row of ``weights`` (``[C, T]``), the gradient of
    ``sum_t log pi(a_t|s_t) w_t / episodes`` in the actor's ``P`` parameters (flattened in
    ``actor.parameters()`` order): the estimate of the objective's gradient (ascent direction).

    Example:
        >>> from tensordict.nn import TensorDictModule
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
        log_prob = _log_prob(actor, pool.observation[lo:hi], pool.action[lo:hi])
        grads = torch.autograd.grad(
            log_prob, params, grad_outputs=(weights[:, lo:hi] / (last - first)).to(log_prob.dtype), is_grads_batched=True
        )
        out.append(torch.cat([g.reshape(weights.shape[0], -1) for g in grads], 1))
    return torch.stack(out, 1).detach()


def gradient_statistics(grads: Tensor, reference: Tensor) -> dict:
    """Statistics of ``B`` gradient estimates ``grads`` (``[B, P]``) against ``reference`` (``[P]``).

    ``total_variance``: the trace of their covariance (per-coordinate variance over the
    batches with ``correction=1``, summed); ``mean_norm``: ``|mean|``; ``cosine``: of the
    mean against ``reference``; ``noise_to_signal``: ``total_variance / |mean|^2``.
    Computed in float64.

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


# ----------------------------------------------------------------------------- critic
#: :func:`fit_value`'s Adam steps take random minibatches of this many steps of larger data
FIT_BATCH = 4096


def fit_value(critic, pool: Episodes, gamma: float, *, steps: int, lr: float, seed: int = 0) -> tuple:
    """Fits ``critic`` (a ``V(s)`` module writing ``"state_value"``) by ``steps`` Adam steps on the
    discounted Monte-Carlo returns of ``pool``'s episodes (full batch, or random minibatches of
    :data:`FIT_BATCH` steps of larger data), a fifth of the episodes held out.

    The critic's output is scaled to the returns' mean and spread (``V = mean + std * out``).
    Returns ``(value, r2)``: ``value`` maps ``[T, *obs]`` observations to ``[T]`` values,
    ``r2`` is the explained variance on the held-out episodes.

    Example:
        >>> from omegaconf import OmegaConf
        >>> from torchrl.data import Unbounded
        >>> from pg_modules.app.builders.modules import build_critic
        >>> critic = build_critic(OmegaConf.create({"name": "mlp", "hidden": [8], "activation": "tanh"}), Unbounded((1,)))
        >>> obs = torch.arange(10.0).reshape(10, 1)
        >>> pool = Episodes(obs, obs, torch.zeros(10), torch.ones(10), torch.ones(10).bool(), torch.ones(10).bool(),
        ...                 torch.ones(10, dtype=torch.long))
        >>> value, r2 = fit_value(critic, pool, 0.9, steps=5, lr=1e-2)
        >>> value(obs).shape
        torch.Size([10])
    """
    from tensordict import TensorDict

    target = discounted_return(_time_major(pool.reward), _time_major(pool.done), gamma, terminated=_time_major(pool.terminated))
    target = target.reshape(-1)
    held = max(1, len(pool) // 5)
    split = int(pool.lengths[: len(pool) - held].sum())
    offset, scale = float(target[:split].mean()), float(target[:split].std()) if split > 1 else 1.0
    scale = scale if scale > 1e-8 else 1.0
    in_key, out_key = critic.in_keys[0], critic.out_keys[0]

    def raw(observation):
        return critic(TensorDict({in_key: observation}, batch_size=[observation.shape[0]])).get(out_key).reshape(-1)

    def value(observation):
        return offset + scale * raw(observation)

    params = [p for p in critic.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(params, lr=lr)
    x, y = pool.observation[:split], (target[:split] - offset) / scale
    generator = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        if split > FIT_BATCH:  # a random minibatch of the regression data
            rows = torch.randint(split, (FIT_BATCH,), generator=generator)
            loss = (raw(x[rows]) - y[rows]).pow(2).mean()
        else:
            loss = (raw(x) - y).pow(2).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        test_x, test_y = pool.observation[split:], target[split:]
        residual = (value(test_x) - test_y).pow(2).mean()
        r2 = float(1 - residual / test_y.var(correction=0).clamp_min(1e-12)) if len(test_y) > 1 else float("nan")
    return value, r2


def _critic_value(critic):
    """The ``value`` function (see :func:`fit_value`) of a checkpoint's trained critic, as it is."""
    from tensordict import TensorDict

    in_key, out_key = critic.in_keys[0], critic.out_keys[0]

    def value(observation):
        return critic(TensorDict({in_key: observation}, batch_size=[observation.shape[0]])).get(out_key).reshape(-1)

    return value


def _value_r2(value, pool: Episodes, gamma: float) -> float:
    with torch.no_grad():
        target = discounted_return(
            _time_major(pool.reward), _time_major(pool.done), gamma, terminated=_time_major(pool.terminated)
        ).reshape(-1)
        residual = (value(pool.observation) - target).pow(2).mean()
        return float(1 - residual / target.var(correction=0).clamp_min(1e-12))


# ----------------------------------------------------------------------------- one snapshot
def diagnose(cfg: DictConfig, actor, env, *, critic=None, seed: int = 0, log=print) -> dict:
    """Every statistic of one policy snapshot: ``{"rows": [...], "info": {...}}``.

    ``actor``: the snapshot's stochastic policy; ``env``: the batched env to collect on;
    ``critic``: with ``diagnostics.critic=checkpoint``, the snapshot's trained ``V(s)``
    (else one is built with :func:`~pg_modules.app.builders.modules.build_critic` and fitted,
    :func:`fit_value`). Each row holds the choice, the :func:`gradient_statistics` and
    ``relative_variance`` (against the total-return row).
    """
    from pg_modules.app.builders.modules import build_critic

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
    if needs_fit:
        assert critic_pool is not None  # drawn when needs_fit
        critic = build_critic(cfg.network, env.observation_spec, action_spec=env.action_spec)
        value, r2 = fit_value(critic, critic_pool, gamma, steps=d.critic_steps, lr=d.critic_lr, seed=seed)
        critic_source = f"fitted on {n_critic} episodes ({d.critic_steps} Adam steps)"
    else:
        value = _critic_value(critic)
        r2 = _value_r2(value, ref_pool, gamma)
        critic_source = "the checkpoint's critic"
    timings["critic_s"] = time.perf_counter() - start
    log(f"  V(s): {critic_source}, R^2 {r2:.3f} on held-out discounted returns ({timings['critic_s']:.1f} s)")

    start = time.perf_counter()
    weights = choice_weights(
        batch_pool, rows, gamma=gamma, lambdas=lambdas, nstep=d.nstep, value=value, batch_episodes=d.episodes_per_batch
    )
    grads = batch_gradients(actor, batch_pool, weights, d.episodes_per_batch)  # [C, B, P]
    ref_rows = [rows[1]]  # undiscounted reward-to-go
    ref_weights = choice_weights(ref_pool, ref_rows, gamma=gamma, lambdas=[], nstep=1)
    chunk = math.ceil(n_ref / d.reference_chunks)
    ref_grads = batch_gradients(actor, ref_pool, ref_weights, chunk)[0].double()  # chunk means
    sizes = torch.tensor([min(chunk, n_ref - k) for k in range(0, n_ref, chunk)], dtype=torch.float64)
    reference = (ref_grads * sizes[:, None]).sum(0) / n_ref
    # per-episode variance from the chunk means (Var(chunk mean) = sigma^2 / size), then of the mean
    episode_var = float((sizes[:, None] * (ref_grads - reference) ** 2).sum() / (len(sizes) - 1))
    reference_rse = math.sqrt(episode_var / n_ref) / float(reference.norm())
    # the cosine between the reference's two halves: what noise alone leaves of a perfect agreement
    half = len(sizes) // 2
    halves = [(ref_grads[part] * sizes[part, None]).sum(0) for part in (slice(0, half), slice(half, None))]
    reference_split_cosine = float(torch.nn.functional.cosine_similarity(halves[0], halves[1], dim=0, eps=1e-30))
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


# ----------------------------------------------------------------------------- outputs
HEADER = ("choice", "total variance", "variance / total return's", "noise / signal", "cosine to reference", "norm of mean grad")


def markdown_table(result: dict) -> str:
    """A snapshot's table in markdown (see :data:`HEADER` for the columns).

    Example:
        >>> row = {"choice": CHOICES[0], "total_variance": 2.0, "relative_variance": 1.0, "noise_to_signal": 0.5,
        ...        "cosine": 0.99, "mean_norm": 2.0}
        >>> print(markdown_table({"rows": [row]}).splitlines()[-1])
        | total return G (gamma 1) | 2 | 1 | 0.5 | 0.990 | 2 |
    """
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "|".join(["---"] + ["---:"] * (len(HEADER) - 1)) + "|"]
    for s in result["rows"]:
        lines.append(
            f"| {s['choice'].label} | {s['total_variance']:.4g} | {s['relative_variance']:.3g} | "
            f"{s['noise_to_signal']:.3g} | {s['cosine']:.3f} | {s['mean_norm']:.4g} |"
        )
    return "\n".join(lines)


def _snapshot_text(name: str, result: dict) -> str:
    info = result["info"]
    t = info["timings"]
    critic_part = f", {info['critic_episodes']} for V(s)" if info["critic_episodes"] else ""
    return "\n".join(
        [
            f"## {name}",
            "",
            f"{info['episodes']} episodes collected ({info['batch_episodes']} in the batches, {info['reference_episodes']} "
            f"for the reference{critic_part}; {info['steps']} steps, mean length {info['mean_length']:.1f}), mean return "
            f"{info['mean_return']:.1f} over the batches; {info['parameters']} actor parameters; gamma {info['gamma']:g}; "
            f"V(s): {info['critic']}, R^2 {info['critic_r2']:.3f} on held-out discounted returns. "
            f"Reference |g| {info['reference_norm']:.4g}, relative standard error {info['reference_rse']:.3f}, "
            f"cosine between its two halves {info['reference_split_cosine']:.3f}. "
            f"Collection {t['collect_s']:.1f} s, critic {t['critic_s']:.1f} s, gradients {t['gradients_s']:.1f} s.",
            "",
            markdown_table(result),
            "",
            "",
        ]
    )


def _settings_text(cfg: DictConfig, checkpoint: str | None, elapsed: float) -> str:
    d = cfg.diagnostics
    return "\n".join(
        [
            f"# Policy-gradient variance: {cfg.env.id}",
            "",
            f"`python -m pg_modules.app.diagnostics env={cfg.env.name}"
            + (f" diagnostics.checkpoint={checkpoint}" if checkpoint else "")
            + f"` (seed {cfg.seed}, network {cfg.network.name}, head {cfg.head.name}; {elapsed:.0f} s).",
            "",
            f"Each choice weights `grad log pi(a_t|s_t)` by its `w_t`; a batch gradient is "
            f"`sum_t grad log pi(a_t|s_t) w_t / {d.episodes_per_batch}` over {d.episodes_per_batch} whole episodes, and "
            f"the statistics are over {d.batches} independent batches of the same fixed policy: total variance = "
            "trace of the covariance of the batch gradient (correction 1); noise / signal = total variance / |mean|^2 "
            "(free of the weights' scale, which discounting shrinks); cosine = between the mean batch gradient and the "
            f"reference gradient, the mean undiscounted reward-to-go estimate over {d.reference_episodes} separate "
            "episodes, unbiased for the gradient of the undiscounted return E[sum_t r_t] (total return and reward-to-go "
            "are unbiased for it too; discounting, the batch-mean baseline and bootstrapping from a learned V are not). "
            "Every estimate also has noise: a cosine below 1 is partly noise, of the reference (the cosine between its "
            f"two halves shows how much) and of the mean (relative standard error sqrt(noise / signal / {d.batches})). "
            "The discounted choices use gamma and V(s), a V critic "
            "regressed on discounted Monte-Carlo returns; the advantages come from `pg_modules.advantages.functional`.",
            "",
            "",
        ]
    )


def _write_csv(path: Path, results: dict) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            [
                "snapshot",
                "choice",
                "label",
                "total_variance",
                "relative_variance",
                "noise_to_signal",
                "cosine",
                "mean_norm",
                "unbiased",
            ]
        )
        for name, result in results.items():
            for s in result["rows"]:
                c = s["choice"]
                writer.writerow(
                    [
                        name,
                        c.key,
                        c.label,
                        s["total_variance"],
                        s["relative_variance"],
                        s["noise_to_signal"],
                        s["cosine"],
                        s["mean_norm"],
                        c.unbiased,
                    ]
                )


FAMILY_COLORS = {"mc": "tab:blue", "baseline": "tab:green", "bootstrap": "tab:orange"}


def _plot(path: Path, results: dict, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch
    from matplotlib.ticker import MaxNLocator

    fig, axes = plt.subplots(
        len(results), 2, figsize=(12, 0.45 * len(next(iter(results.values()))["rows"]) * len(results) + 1.5), squeeze=False
    )
    for (name, result), (ax_var, ax_cos) in zip(results.items(), axes, strict=True):
        rows = result["rows"]
        labels = [s["choice"].label for s in rows]
        colors = [FAMILY_COLORS[s["choice"].family] for s in rows]
        y = range(len(rows))
        variances = [s["total_variance"] for s in rows]
        ax_var.barh(y, variances, color=colors)
        ax_var.set_xscale("log")
        positive = [v for v in variances if v > 0]
        if positive:  # bars from a decade below the smallest, room for the labels right of the largest
            ax_var.set_xlim(min(positive) / 10, max(positive) * 8)
        ax_var.set_yticks(list(y), labels)
        ax_var.invert_yaxis()
        ax_var.set_xlabel("trace of the covariance of the batch gradient (log scale)")
        for i, s in enumerate(rows):
            ax_var.text(s["total_variance"], i, f" x{s['relative_variance']:.2g}", va="center", fontsize=8)
        info = result["info"]
        # zoomed on the cosines (they sit near 1); the dashed line: the reference halves' cosine, a noise level
        low = min([s["cosine"] for s in rows] + [info["reference_split_cosine"]])
        left = max(-1.0, math.floor((low - 0.25 * (1 - low) - 1e-3) * 100) / 100)
        ax_cos.barh(y, [s["cosine"] - left for s in rows], left=left, color=colors)
        ax_cos.set_yticks(list(y), [""] * len(rows))
        ax_cos.invert_yaxis()
        ax_cos.set_xlim(left, 1.0 + 0.12 * (1.0 - left))
        ax_cos.axvline(1.0, color="black", lw=0.8)
        ax_cos.axvline(info["reference_split_cosine"], color="gray", ls="--", lw=1.0)
        ax_cos.xaxis.set_major_locator(MaxNLocator(5))
        ax_cos.set_xlabel("cosine (axis zoomed); dashed: the reference halves' cosine")
        ax_var.set_title(f"{name}\ntotal variance (x: relative to the total return's)", fontsize=10)
        ax_cos.set_title("\ncosine of the mean gradient to the reference", fontsize=10)
        for i, s in enumerate(rows):
            ax_cos.text(max(s["cosine"], left), i, f" {s['cosine']:.3f}", va="center", fontsize=8)
        for ax in (ax_var, ax_cos):
            ax.grid(axis="x", alpha=0.3)
    handles = [
        Patch(color=c, label=f)
        for f, c in (
            ("Monte-Carlo return", FAMILY_COLORS["mc"]),
            ("return - baseline", FAMILY_COLORS["baseline"]),
            ("bootstrapped from V", FAMILY_COLORS["bootstrap"]),
        )
    ]
    fig.legend(handles=handles, loc="lower center", ncol=3, frameon=False)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ----------------------------------------------------------------------------- entry
def _snapshot_env(cfg: DictConfig, seed: int, normalization: dict | None):
    """The env to collect on: raw rewards, observation statistics frozen (the checkpoint's)."""
    from pg_modules.app.builders.envs import make_env, make_eval_env
    from pg_modules.envs.normalization import load_normalization_state_dict

    num_envs = cfg.diagnostics.num_envs or cfg.env.num_envs
    if not cfg.env.get("normalize_observations", False):
        return make_env(cfg.env, seed=seed, num_envs=num_envs, evaluation=True)
    train_env = make_env(cfg.env, seed=seed, num_envs=1)
    if normalization:
        load_normalization_state_dict(train_env, normalization)
    return make_eval_env(cfg.env, train_env, seed=seed, num_envs=num_envs)


def fresh_snapshot(cfg: DictConfig):
    """``(actor, env)``: the policy ``train.py`` starts from with ``cfg``'s ``seed`` (the same
    parameters: the trainer's seeding and builder), in float32, and the env to collect on."""
    from pg_modules.app.algorithms.factory import build_model

    torch.manual_seed(cfg.seed)
    env = _snapshot_env(cfg, cfg.seed, None)
    actor, _ = build_model(cfg, env, "cpu", torch.float32)
    return actor, env


def load_snapshot(saved: dict, env, *, where: str = "checkpoint"):
    """``(actor, critic)`` of a train.py checkpoint (``saved``: its loaded dict) on ``env``: the
    model of the checkpoint's own config, built by the trainer's builders and loaded through its
    loss's state dict, as a resume does (``critic`` is ``None`` when the algo trains none).

    Example:
        >>> from pg_modules.app.builders.envs import make_env
        >>> from pg_modules.app.algorithms.factory import build_loss, build_model
        >>> from hydra import compose, initialize_config_dir
        >>> with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        ...     cfg = compose("config", overrides=["algo=a2c"])
        >>> env = make_env(cfg.env, num_envs=2)
        >>> actor, critic = build_model(cfg, env)
        >>> saved = {"config": OmegaConf.to_container(cfg, resolve=True), "loss": build_loss(cfg.algo, actor, critic).state_dict()}
        >>> loaded, loaded_critic = load_snapshot(saved, env)
        >>> all(torch.equal(a, b) for a, b in zip(loaded.parameters(), actor.parameters()))
        True
    """
    from pg_modules.app.algorithms.factory import build_loss, build_model

    trained = OmegaConf.create(saved["config"])
    precision = getattr(torch, saved.get("precision", "float32"))
    actor, critic = build_model(trained, env, "cpu", precision)
    loss = build_loss(trained.algo, actor, critic)
    try:
        loss.load_state_dict(saved["loss"])
    except (RuntimeError, KeyError, ValueError) as error:
        raise ConfigError(
            f"{where}: its weights do not fit the model of its own config: {str(error).strip().splitlines()[0]}"
        ) from None
    return actor, critic


def run(cfg: DictConfig, out_dir: str | Path, log=print) -> dict:
    """Validates ``cfg`` (a composed ``diagnostics`` config), diagnoses its snapshots and
    writes the outputs to ``out_dir``; returns ``{snapshot name: diagnose() result}``.
    A bad value raises :class:`~pg_modules.app.config.ConfigError` before anything is built."""
    run_cfg = cfg.copy()
    with open_dict(run_cfg):  # the run config's keys, without this tool's own group
        run_cfg.pop("diagnostics")
    validate(run_cfg)
    validate_diagnostics(cfg)
    if cfg.algo.name in OFF_POLICY_ALGOS and cfg.diagnostics.fresh:
        raise ConfigError("algo.name = 'ddpg': a deterministic policy has no score-function gradient: use an on-policy algo")
    d = cfg.diagnostics
    saved = None
    if d.checkpoint is not None:
        from pg_modules.app.trainers.common import load_checkpoint

        try:
            saved = load_checkpoint(checkpoint_file(d.checkpoint), map_location="cpu")
        except Exception as error:  # noqa: BLE001 - any unreadable file is a config error here
            raise ConfigError(
                f"diagnostics.checkpoint = {d.checkpoint!r}: cannot be read: {str(error).splitlines()[0]}"
            ) from None
        _check_snapshot_config(cfg, saved)

    from pg_modules.app.trainers.base import resolve_device_and_threads

    resolve_device_and_threads(cfg)  # threads
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    snapshots = []  # (name, actor, critic, env)
    if d.fresh:
        actor, env = fresh_snapshot(cfg)
        snapshots.append((f"fresh policy (seed {cfg.seed:d})", actor, None, env))
    if saved is not None:
        env = _snapshot_env(cfg, cfg.seed, saved.get("normalization"))
        actor, critic = load_snapshot(saved, env, where=f"diagnostics.checkpoint = {d.checkpoint!r}")
        name = f"checkpoint ({saved.get('frames', '?')} frames, eval {_fmt(saved.get('last_eval'))})"
        snapshots.append((name, actor, critic if d.critic == "checkpoint" else None, env))

    results = {}
    for k, (name, actor, critic, env) in enumerate(snapshots):
        log(f"[diagnostics] {name}")
        results[name] = diagnose(cfg, actor, env, critic=critic, seed=cfg.seed + 1_000 * (k + 1), log=log)
        env.close()
    elapsed = time.perf_counter() - start

    text = _settings_text(cfg, d.checkpoint, elapsed) + "\n".join(_snapshot_text(name, r) for name, r in results.items())
    (out_dir / f"{OUT_NAME}.md").write_text(text)
    _write_csv(out_dir / f"{OUT_NAME}.csv", results)
    _plot(out_dir / f"{OUT_NAME}.png", results, f"Policy-gradient estimators on {cfg.env.id}: variance and bias")
    for name, result in results.items():
        log(f"\n{name}\n{markdown_table(result)}")
    log(f"\n[diagnostics] {elapsed:.1f} s; wrote {OUT_NAME}.md, .csv, .png to {out_dir}")
    return results


def _fmt(x) -> str:
    return "?" if x is None else f"{x:.1f}"


def main() -> None:
    """``python -m pg_modules.app.diagnostics [overrides]``: Hydra composes ``conf/diagnostics.yaml``."""
    import hydra
    from hydra.core.hydra_config import HydraConfig

    @hydra.main(config_path=str(CONF_DIR), config_name="diagnostics", version_base=None)
    def _main(cfg: DictConfig) -> None:
        import logging

        logging.getLogger("torchrl").setLevel(logging.WARNING)
        out = cfg.diagnostics.out or HydraConfig.get().runtime.output_dir
        try:
            run(cfg, out)
        except ConfigError as error:
            print(f"config error: {error}", file=sys.stderr)
            sys.exit(2)

    _main()


if __name__ == "__main__":
    main()

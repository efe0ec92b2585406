"""The ``collector=`` group: which TorchRL collector runs the envs (``collector.kind``).

* ``single`` (default): :class:`torchrl.collectors.Collector`, envs and policy in the training
  process. The fastest choice on one machine for everything this project ships: the vector
  envs already step many games at once (the ALE's own threads for Atari).
* ``multi_sync``: :class:`torchrl.collectors.MultiSyncCollector`, ``collector.workers``
  processes, each with its own copy of the env (``env.num_envs`` envs) and of the policy; a
  batch holds one rollout of every worker, concatenated along the env dimension (``workers x
  num_envs`` envs). For envs whose step is slow in Python and a machine with cores to spare.
* ``multi_async``: :class:`torchrl.collectors.MultiAsyncCollector`, the same workers, each
  batch from whichever worker finished first while the others keep collecting (on-policy
  losses see data up to one update old).
* ``ray``: :class:`torchrl.collectors.distributed.RayCollector`, ``collector.workers``
  collectors as Ray actors, on the machines of a Ray cluster (``collector.ray_address``; null
  starts a local Ray). Needs ``pip install "ray[default]"``.

The worker processes rebuild the env from its config (:func:`~pg_modules.app.builders.envs.make_env`), so the
training process keeps its env only for the specs. With workers, an env's own state that the
trainer reads (observation/reward normalisation statistics) would stay in the workers: those
combinations are refused by :mod:`pg_modules.app.config`.

Example:
    >>> COLLECTOR_KINDS
    ('single', 'multi_sync', 'multi_async', 'ray')
    >>> from omegaconf import OmegaConf
    >>> frames_per_batch(OmegaConf.create({"kind": "multi_sync", "workers": 2}), 40)
    80
"""

from __future__ import annotations

import functools

from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector, MultiAsyncCollector, MultiSyncCollector
from torchrl.weight_update import SharedMemWeightSyncScheme

from pg_modules.app.builders.envs import make_env

__all__ = [
    "CollectionStopped",
    "StoppablePolicy",
    "COLLECTOR_KINDS",
    "COLLECTOR_MODES",
    "make_collector",
    "frames_per_batch",
    "num_workers",
    "in_workers",
    "frames_collected",
]

COLLECTOR_KINDS = ("single", "multi_sync", "multi_async", "ray")
#: ``collector.mode``: whole episodes per batch, or ``steps_per_env`` steps of every env
COLLECTOR_MODES = ("episodes", "steps")


def in_workers(collector_cfg) -> bool:
    """Whether the collector runs the policy in other processes (its copies need new weights)."""
    return collector_cfg.get("kind", "single") != "single"


def num_workers(collector_cfg) -> int:
    """Collection processes (or Ray actors) of a ``collector`` config node (1 for ``single``)."""
    return 1 if collector_cfg.get("kind", "single") == "single" else collector_cfg.workers


def frames_per_batch(collector_cfg, per_worker: int) -> int:
    """Frames of one batch the trainer sees: every worker's rollout for ``multi_sync``, one
    worker's for the others."""
    return per_worker * num_workers(collector_cfg) if collector_cfg.get("kind", "single") == "multi_sync" else per_worker


def frames_collected(collector) -> int:
    """Frames a collector has produced so far (episodes still in flight included)."""
    frames = getattr(collector, "_frames", None)
    return collector.collected_frames if frames is None else frames


def make_collector(cfg, env, policy, *, frames_per_batch: int, seed: int, **options):
    """The collector of ``cfg.collector.kind`` over ``env`` (or, with workers, copies of it
    rebuilt from ``cfg.env``), ``frames_per_batch`` frames per batch per worker; ``options``
    go to TorchRL's collector as they are. Workers' envs are seeded from ``seed`` (one seed each)."""
    kind = cfg.collector.get("kind", "single")
    if kind == "single":  # ``env`` is seeded already
        return Collector(env, policy, frames_per_batch=frames_per_batch, **options)
    env.close()  # the workers make their own; this one only gave the specs
    workers = cfg.collector.workers
    make = functools.partial(make_env, cfg.env)
    # each worker's batch is sent over (never refilled in place), and its trajectory ids are its own
    options.pop("return_same_td", None)
    options.pop("track_traj_ids", None)
    if kind == "ray":
        from torchrl.collectors.distributed import RayCollector

        options.pop("total_frames", None)
        address = cfg.collector.get("ray_address")
        collector = RayCollector(
            [make] * workers,
            policy,
            frames_per_batch=frames_per_batch,
            total_frames=2**62,  # RayCollector stops at its budget (-1 would collect nothing): the trainer stops first
            collector_class=Collector,
            collector_kwargs=options,
            num_collectors=workers,
            sync=False,
            ray_init_config={"address": address} if address else {"num_cpus": workers},
            remote_configs={"num_cpus": 1},
        )
    else:
        sync = kind == "multi_sync"
        collector = (MultiSyncCollector if sync else MultiAsyncCollector)(
            [make] * workers,
            policy,
            frames_per_batch=frames_per_batch * (workers if sync else 1),
            **({"cat_results": 0} if sync else {}),  # [workers x num_envs, time]: the envs side by side
            # workers keep their own copy of the weights, replaced by update_policy_weights_() after
            # each update (TorchRL 0.16's default; a policy call never mixes two versions)
            weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},
            **options,
        )
    collector.set_seed(seed)
    return collector


class CollectionStopped(RuntimeError):
    """Raised by :class:`StoppablePolicy` before a step the trainer no longer wants."""


class StoppablePolicy(TensorDictModuleBase):
    """A collector's ``policy`` that asks ``should_stop()`` before each env step and raises
    :class:`CollectionStopped` when it says so: a batch then ends mid-rollout, at a signal or at
    the run's budget, however long the batch.

    Args:
        policy: the collection policy (its parameters are used as they are, never copied).
        should_stop: called before each step; true to stop before it.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> policy = StoppablePolicy(TensorDictModule(torch.nn.Linear(2, 1), ["observation"], ["action"]), lambda: False)
        >>> policy(TensorDict({"observation": torch.zeros(3, 2)}, [3]))["action"].shape
        torch.Size([3, 1])
    """

    def __init__(self, policy, should_stop):
        super().__init__()
        self.policy = policy
        self.in_keys, self.out_keys = list(policy.in_keys), list(policy.out_keys)
        self._should_stop = should_stop

    def forward(self, tensordict):
        if self._should_stop():
            raise CollectionStopped
        return self.policy(tensordict)

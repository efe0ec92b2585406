"""On-policy trainer: REINFORCE, A2C, online actor-critic, Q actor-critic and PPO in one loop.

Design note: the loop is our own, not :class:`torchrl.trainers.Trainer` with hooks.
Collect, update, evaluate and checkpoint read top to bottom in
:meth:`~pg_modules.app.trainers.base.Trainer.train` (shared with the off-policy trainer), the
algorithm in :meth:`OnPolicyTrainer._update`, like CleanRL; TorchRL's Trainer would spread
the same steps over half a dozen registered hooks.

Batches come from TorchRL's :class:`~torchrl.collectors.Collector` in one of two
modes (``collector.mode``), the only difference between the algorithms' loops:

* ``episodes``: whole episodes (``Collector(trajs_per_batch=..., traj_format="cat")``),
  contiguous along one dimension, unfinished episodes held back for the next batch
  (REINFORCE's Monte-Carlo returns need them whole);
* ``steps``: ``env.num_envs x collector.steps_per_env`` frames, shaped ``[envs, time]``
  (A2C's n-step batches, online actor-critic with one step, PPO's rollouts).

An update is one gradient step on the batch (the loss computes its own advantage),
or, for the algorithms with :attr:`~pg_modules.app.algorithms.base.Algorithm.epochs` (PPO: ``algo.epochs``,
``algo.minibatch_size``), the advantage is
computed once on the batch and the loss runs on minibatches drawn without
replacement from a TorchRL replay buffer, ``epochs`` times over.

Rollout values: where the critic shares the actor's trunk (``network.shared_trunk``, A2C and
PPO on Atari) and the collector runs in this process, the collection policy also writes the
critic's ``V(s)`` of every state it visits (:func:`~pg_modules.modules.collection.collection_policy`),
and the update computes the advantage before the loss under ``set_skip_existing(True)``: the
estimator keeps those values and runs the critic only on the next states that are not the next
step's states. The batch was collected with the parameters the update starts from, so the
values are the ones the estimator would compute (as SB3 and CleanRL keep theirs).
"""

from __future__ import annotations

import contextlib
import math
from typing import cast

import torch
from tensordict import TensorDictBase
from tensordict.nn import set_skip_existing
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement

from pg_modules.advantages.temporal_difference import _Estimator
from pg_modules.app.algorithms import algorithm, build_loss, build_model
from pg_modules.app.builders.envs import make_env
from pg_modules.app.trainers import collectors
from pg_modules.app.trainers.base import (
    CONFIG_BUFFERS,
    RUNNING_REWARD_DECAY,
    Trainer,
    steps_batch_frames,
)
from pg_modules.app.trainers.optim import flatten_parameters, make_optimizer
from pg_modules.modules.collection import collection_policy

__all__ = ["OnPolicyTrainer", "make_collector", "CONFIG_BUFFERS", "RUNNING_REWARD_DECAY"]


class OnPolicyTrainer(Trainer):
    """Trains an on-policy algorithm (``algo=reinforce|a2c|online_ac|qac|ppo``) from a full run config.

    The run folder, seeding, logging, evaluation and checkpoints are :class:`~pg_modules.app.trainers.base.Trainer`'s;
    this class builds the model, the loss and the collector of its ``collector.mode``, and
    turns each batch into one gradient step (or PPO's epochs of minibatches).

    Example:
        >>> import tempfile
        >>> from hydra import compose, initialize_config_dir
        >>> from pg_modules.app.config import CONF_DIR
        >>> with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        ...     cfg = compose("config", overrides=["total_frames=600", "env.num_envs=2", "eval.episodes=1",
        ...                                        "collector.episodes_per_batch=2", "logger.progress_bar=false"])
        >>> result = OnPolicyTrainer(cfg, tempfile.mkdtemp()).train()  # doctest: +ELLIPSIS
        [eval] ...
        >>> result["frames"] >= 600
        True
    """

    def _make_env(self):
        # fixed-length batches on the CPU from our lean gym env: a device-less env (CPU tensors),
        # so that the collector skips its per-step casts to the storing device (+~10% collector
        # steps/s, benchmarks/env_step_rate.py; about -0.2 ms per 40-frame A2C batch on CartPole)
        cfg = self.cfg
        return make_env(cfg.env, seed=cfg.seed, device=None if _device_less_env(cfg, self.device) else "cpu")

    def _build(self) -> None:
        cfg = self.cfg
        actor, critic = build_model(cfg, self.env, self.device, self.precision)
        self.actor = actor.to(self.device)
        self.critic = critic
        self.loss = build_loss(cfg.algo, self.actor, critic.to(self.device) if critic is not None else None).to(self.device)
        # one flat buffer for every parameter: the optimizer step, clipping and zeroing act on
        # one tensor (~-0.2 ms per A2C update on CartPole; see flatten_parameters)
        self.flat_parameters = flatten_parameters(self.loss.parameters())
        self.parameters = [self.flat_parameters] if self.flat_parameters is not None else list(self.loss.parameters())
        # fused: one kernel for the whole step where the optimizer has one (Adam: PPO on Atari ~4.0 -> ~1.4 ms per step)
        self.optimizer = make_optimizer(cfg.optim, self.parameters, fused=True)
        # env.reward_clipping (Atari): the losses see sign(reward); logs and evaluation the raw score
        self.reward_clipping = bool(cfg.env.get("reward_clipping", False))
        self.minibatches = None  # PPO-style updates: a buffer to draw minibatches from
        if algorithm(cfg.algo.name).epochs:
            self.epochs, self.minibatch_size = cfg.algo.epochs, cfg.algo.minibatch_size
            self.minibatches = ReplayBuffer(
                storage=LazyTensorStorage(self.frames_per_batch, device=self.device),
                sampler=SamplerWithoutReplacement(),
                batch_size=self.minibatch_size,
            )

    def _make_collector(self) -> Collector:
        cfg = self.cfg
        # a critic bootstraps from ("next", "observation"); with reward normalisation, which scales
        # ("next", "reward"), raw episode totals come from ("next", "episode_reward")
        keep_next = self.critic is not None or cfg.env.get("normalize_rewards", False)
        # the collector samples with a lean stand-in of a categorical actor (its parameters, the
        # same draws; ~+20% steps/s on CartPole A2C, see CategoricalSampler); else the actor itself
        value_key = getattr(self.loss.tensor_keys, "value", None)
        # rollout values: with a critic that shares the actor's trunk, the policy also writes V(s)
        # (the critic's head on the trunk output it computes anyway), which the update's estimator
        # keeps (_update); exact where the batch was collected with the parameters the update
        # starts from: a collector in this process, between two updates
        rollout_critic = self.critic if not collectors.in_workers(cfg.collector) and self._td_estimator() else None
        self.collection_policy = collection_policy(self.actor, rollout_critic, value_key)
        self.rollout_values = value_key is not None and value_key in self.collection_policy.out_keys
        policy = self.collection_policy
        if not collectors.in_workers(cfg.collector):  # in this process: a signal or the budget ends a batch mid-rollout
            policy = collectors.StoppablePolicy(policy, self._collection_should_stop)
        collector = make_collector(cfg, self.env, policy, self.device, keep_next, seed=cfg.seed + self.frames)
        # a copy of the policy elsewhere (worker processes, another device) gets the new weights after each update
        self.remote_policy = collectors.in_workers(cfg.collector) or collector.policy is not policy
        return collector

    @property
    def frames_per_batch(self) -> int:
        """Frames of one batch in ``collector.mode=steps`` (the only mode of the epoch algorithms)."""
        return steps_batch_frames(self.cfg)

    # ------------------------------------------------------------------ update
    def _update(self, batch: TensorDictBase, frames_before_batch: int) -> dict | None:
        self._anneal_learning_rate(frames_before_batch)
        raw_reward = batch.get(("next", "reward"))
        if self.reward_clipping:
            batch.set(("next", "reward"), raw_reward.sign())
        if self.rollout_values or self.minibatches is not None:
            # advantage and value target once for the batch (the losses use them when present);
            # with rollout values the estimator keeps the collector's V(s_t) and runs the critic
            # only on the next states that are not the next step's states (the batch's last
            # step, episode ends); on a copy: the collector refills its own tensordict
            batch = batch.copy()
            with torch.no_grad(), set_skip_existing(True) if self.rollout_values else contextlib.nullcontext():
                self.loss.value_estimator(batch)
        if self.minibatches is None:
            losses, grad_norm = self._gradient_step(batch)
        else:
            # PPO: `epochs` passes over shuffled minibatches
            self.minibatches.empty()
            # the minibatches need no next states once the advantage is in (docs/design.md)
            self.minibatches.extend(batch.exclude("next").reshape(-1))
            steps = []
            for _ in range(self.epochs * math.ceil(batch.numel() / self.minibatch_size)):
                steps.append(self._gradient_step(self.minibatches.sample()))
            # averaged over the gradient steps (torch.stack of tensordicts: a tensordict, TensorDict's __torch_function__)
            losses = cast(TensorDictBase, torch.stack([step[0] for step in steps]).mean(dim=0))
            grad_norm = torch.stack([norm for _, norm in steps if norm is not None]).mean()  # each step's (grad_norm=True)
        if self.remote_policy:
            self.collector.update_policy_weights_()
        self.updates += 1
        self._since_log.append((losses, grad_norm))
        self._track_episodes(batch, raw_reward)
        return self._row() if self.log_due() else None

    def _td_estimator(self) -> bool:
        """Whether the loss's value estimator is one of ours that runs a critic (TD family, GAE)."""
        return self.critic is not None and isinstance(self.loss.value_estimator, _Estimator)

    def _log_extra(self) -> dict:
        return {"train/lr": self.optimizer.param_groups[0]["lr"]}


def _device_less_env(cfg, device: torch.device) -> bool:
    """Whether the training env can be device-less: ``collector.mode=steps`` on the CPU with a
    lean env (``env.backend=gym`` or ``atari``) and no normalisation transforms."""
    return (
        cfg.collector.mode == "steps"
        and device.type == "cpu"
        and cfg.env.backend in ("gym", "atari")
        and not any(cfg.env.get(key, False) for key in ("normalize_observations", "normalize_rewards"))
    )


def make_collector(cfg, env, policy, device, store_next_observation: bool, seed: int = 0):
    """The collector of ``cfg.collector.kind`` (:mod:`~pg_modules.app.trainers.collectors`) in the
    mode of ``cfg.collector.mode`` (see the module docstring).

    A device-less ``env`` (``env.device is None``, CPU tensors) gets a collector without
    devices: no per-step casts (see :func:`_device_less_env`)."""
    devices = dict(policy_device=device, storing_device=device, env_device="cpu") if env.device is not None else {}
    options = dict(
        total_frames=-1,
        **devices,
        auto_register_policy_transforms=False,
        # when nothing reads ("next", "observation") (no critic), don't store it twice
        compact_obs=not store_next_observation,
    )
    if cfg.collector.mode == "episodes":
        return collectors.make_collector(
            cfg,
            env,
            policy,
            seed=seed,
            # a chunk within the budget (the trainer stops at the first chunk that reaches it)
            frames_per_batch=min(
                cfg.collector.frames_per_batch, -(-cfg.total_frames // env.batch_size.numel()) * env.batch_size.numel()
            ),
            trajs_per_batch=cfg.collector.episodes_per_batch,
            traj_format="cat",
            **options,
        )
    # fixed-length batches need no trajectory ids, and each batch is used up before the next
    # one is collected, so the collector may refill the same tensordict (about +40% steps/s
    # on CartPole's 40-frame batches, benchmarks/env_step_rate.py)
    return collectors.make_collector(
        cfg,
        env,
        policy,
        seed=seed,
        frames_per_batch=cfg.env.num_envs * cfg.collector.steps_per_env,
        track_traj_ids=False,
        return_same_td=True,
        **options,
    )

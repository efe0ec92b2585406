"""Off-policy trainer: DDPG (``algo=ddpg``) from a replay buffer, on the shared trainer skeleton.

Each batch of ``env.num_envs x collector.steps_per_env`` frames from TorchRL's
:class:`~torchrl.collectors.Collector` (the deterministic actor plus exploration noise,
:func:`~pg_modules.modules.exploration_policy`; uniform random actions for the first
``algo.init_random_frames`` frames, the collector's ``init_random_frames``) goes into a
:class:`~torchrl.data.ReplayBuffer` (``algo.buffer_size`` transitions in a
``LazyTensorStorage`` in memory, or a ``LazyMemmapStorage`` on disk with
``algo.buffer_storage=disk``; only the entries the loss reads are stored). Once the buffer holds
more than ``algo.learning_starts`` transitions, every collected frame earns ``algo.updates_per_frame``
gradient steps (the update-to-data ratio), each on ``algo.batch_size`` transitions sampled
uniformly, followed by a Polyak update of the target networks
(:class:`pg_modules.objectives.SoftUpdate`: TorchRL's, fused; ``algo.tau``). The Gaussian noise (or the
Ornstein-Uhlenbeck process's scale) anneals over ``algo.noise_annealing_frames``.

Run folder, seeding, logging, the progress bar, deterministic evaluation, checkpoints, resume
and their validation are :class:`~pg_modules.app.trainers.base.Trainer`'s, as for the on-policy
trainer, training rows too (every ``logger.interval_frames`` frames, the means over the updates
in between).

Checkpoints: ``checkpoint.pt`` holds the weights (target networks included), the optimizer,
the exploration noise's annealed scale, the counters and the update credit; with
``algo.save_buffer=true`` (the default) the replay buffer is saved beside it
(:mod:`pg_modules.app.trainers.replay_buffer`).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import cast

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.collectors import Collector
from torchrl.modules import AdditiveGaussianModule

from pg_modules.app.algorithms import build_loss, build_model
from pg_modules.app.algorithms.ddpg import BUFFER_ON_RESUME, BUFFER_STORAGES
from pg_modules.app.builders.envs import make_env
from pg_modules.app.trainers import collectors
from pg_modules.app.trainers.base import Trainer
from pg_modules.app.trainers.checkpoint import find_checkpoint
from pg_modules.app.trainers.errors import ResumeError
from pg_modules.app.trainers.on_policy import _device_less_env
from pg_modules.app.trainers.optim import make_optimizer
from pg_modules.app.trainers.replay_buffer import (
    BUFFER_DIR,
    ReplayBufferError,
    load_replay_buffer,
    make_replay_buffer,
    previous_copy,
    save_replay_buffer,
)
from pg_modules.modules import exploration_noise, noisy_collection_policy
from pg_modules.objectives import SoftUpdate

__all__ = [
    "OffPolicyTrainer",
    "BUFFER_STORAGES",
    "BUFFER_ON_RESUME",
    "noise_sigma",
]


log = logging.getLogger(__name__)


class OffPolicyTrainer(Trainer):
    """Trains ``algo=ddpg`` from a full run config (module docstring).

    Example:
        >>> import tempfile
        >>> from hydra import compose, initialize_config_dir
        >>> from pg_modules.app.config import CONF_DIR
        >>> with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        ...     cfg = compose("config", overrides=["algo=ddpg", "env=pendulum", "total_frames=300",
        ...                   "algo.init_random_frames=100", "algo.learning_starts=100", "algo.batch_size=32",
        ...                   "network.hidden=[32]", "eval.episodes=1", "eval.max_steps=50", "logger.progress_bar=false"])
        >>> result = OffPolicyTrainer(cfg, tempfile.mkdtemp()).train()  # doctest: +ELLIPSIS
        [eval] ...
        >>> result["frames"], result["updates"]  # one update per frame after the first 100
        (300, 200)
    """

    def _make_env(self):
        # a device-less CPU env where the on-policy trainer has one (no per-step casts)
        cfg = self.cfg
        return make_env(cfg.env, seed=cfg.seed, device=None if _device_less_env(cfg, self.device) else "cpu")

    def _build(self) -> None:
        cfg, algo = self.cfg, self.cfg.algo
        actor, critic = build_model(cfg, self.env, self.device, self.precision)
        self.actor = actor.to(self.device)
        self.loss = build_loss(algo, self.actor, critic.to(self.device)).to(self.device)
        self.parameters = list(self.loss.parameters())
        actor_params = [p for p in self.loss.actor_network_params.values(True, True) if p.requires_grad]
        critic_params = [p for p in self.loss.value_network_params.values(True, True) if p.requires_grad]
        # one optimizer, one group per network (their own learning rates); fused Adam: one
        # kernel for all parameters (the bare loop's per-parameter Adam costs ~5% of an update)
        self.optimizer = make_optimizer(
            cfg.optim,
            [{"params": actor_params, "lr": self._configured_lrs()[0]}, {"params": critic_params, "lr": cfg.optim.lr}],
            fused=True,
        )
        self.target_updater = SoftUpdate(self.loss, tau=algo.tau)
        spec = self.env.action_spec
        self.noise = exploration_noise(
            algo.noise,
            spec,
            sigma=algo.noise_sigma,
            sigma_end=algo.noise_sigma_end,
            annealing_frames=algo.noise_annealing_frames,
            theta=algo.ou_theta,
            dt=algo.ou_dt,
        )
        if self.noise is not None:
            self.noise.to(self.device)
        self.anneal_noise = self.noise is not None and algo.noise_annealing_frames > 0
        # the actor then the noise; for Gaussian noise a lean stand-in with the same draws
        self.collection_policy = noisy_collection_policy(self.actor, self.noise)
        self.buffer = make_replay_buffer(algo, self.device)
        self.batch_size, self.updates_per_frame = algo.batch_size, algo.updates_per_frame
        self.learning_starts = algo.learning_starts
        self.learning = False  # whether the buffer has held more than learning_starts transitions
        self.buffer_keys: list[NestedKey] | None = None  # the entries the loss reads, found on the first batch
        self.update_credit = 0.0  # updates earned by collected frames, not yet taken
        # algo.policy_frequency: CleanRL's order (the critic steps, then every k-th update the
        # actor on the updated critic, then the targets); null: one joint step of both losses
        self.policy_frequency = algo.get("policy_frequency")
        self.critic_updates = 0  # critic steps so far (the actor's turn: every policy_frequency-th)
        self._actor_since_log: list[TensorDictBase] = []  # the actor steps' losses since the last row

    def _configured_lrs(self) -> list[float]:
        """``[actor, critic]``: ``algo.actor_lr`` (``null``: ``optim.lr``) and ``optim.lr``."""
        actor_lr = self.cfg.algo.actor_lr
        return [self.cfg.optim.lr if actor_lr is None else actor_lr, self.cfg.optim.lr]

    def _make_collector(self) -> Collector:
        cfg = self.cfg
        frames_per_batch = cfg.env.num_envs * cfg.collector.steps_per_env
        # the uniform random start counts from the run's first frame (a resume does not repeat it),
        # in whole batches (the collector decides per batch)
        random_frames = max(0, cfg.algo.init_random_frames - self.frames)
        random_frames = math.ceil(random_frames / frames_per_batch) * frames_per_batch
        devices = {} if self.env.device is None else dict(policy_device=self.device, storing_device=self.device, env_device="cpu")
        self.remote_policy = collectors.in_workers(cfg.collector)
        return collectors.make_collector(
            cfg,
            self.env,
            self.collection_policy,
            seed=cfg.seed + self.frames,
            frames_per_batch=frames_per_batch,
            total_frames=-1,
            init_random_frames=random_frames or None,
            track_traj_ids=False,
            return_same_td=True,  # the batch is copied into the buffer before the next one
            auto_register_policy_transforms=False,
            **devices,
        )

    # ------------------------------------------------------------------ update
    def _update(self, batch: TensorDictBase, frames_before_batch: int) -> dict | None:
        self._anneal_learning_rate(frames_before_batch)
        frames = batch.numel()
        if self.buffer_keys is None:
            present = set(batch.keys(True, True))
            self.buffer_keys = [key for key in self.loss.in_keys if key in present]
        self.buffer.extend(batch.select(*self.buffer_keys).reshape(-1))
        if self.anneal_noise:
            assert self.noise is not None  # anneal_noise: there is noise
            self.noise.step(frames)
        self._track_episodes(batch, batch.get(("next", "reward")))
        # frames beyond the first learning_starts in the buffer earn updates (SB3's and CleanRL's
        # rule: the first update follows transition learning_starts + 1)
        if self.learning:
            self.update_credit += frames * self.updates_per_frame
        else:
            excess = len(self.buffer) - self.learning_starts
            if excess > 0:
                self.learning = True
                self.update_credit += min(frames, excess) * self.updates_per_frame
        steps = int(self.update_credit)
        self.update_credit -= steps
        updater, sample = self.target_updater, self.buffer.sample
        due = self.log_due()
        for i in range(steps):
            # the gradient norm (a pass over every gradient) only for the last update of a logged
            # batch, unless optim.max_grad_norm clips (then every update computes it)
            grad_norm = due and i == steps - 1
            if self.policy_frequency is None:
                self._since_log.append(self._gradient_step(sample(), grad_norm=grad_norm))
                updater.step()
            else:
                self._critic_then_actor(sample(), grad_norm)
        self.updates += steps
        if steps and self.remote_policy:  # the workers' copies of the actor (and noise) get the new weights
            self.collector.update_policy_weights_()
        if not due:
            return None
        return self._row()

    def _critic_then_actor(self, batch: TensorDictBase, grad_norm: bool) -> None:
        """CleanRL's ddpg_continuous_action update: a critic step on ``batch``; every
        ``policy_frequency``-th one, an actor step on the same batch through the updated critic,
        then the target networks' Polyak step (SB3's DDPG: ``policy_frequency=1``)."""
        loss_value, metrics = self.loss.loss_value(batch)
        critic = TensorDict({"loss_value": loss_value, **metrics}, batch_size=[])
        self._since_log.append(self._gradient_step(batch, grad_norm=grad_norm, losses=critic))
        self.critic_updates += 1
        if self.critic_updates % self.policy_frequency == 0:
            loss_actor, _ = self.loss.loss_actor(batch)
            losses, _ = self._gradient_step(batch, grad_norm=False, losses=TensorDict({"loss_actor": loss_actor}, batch_size=[]))
            self._actor_since_log.append(losses)
            self.target_updater.step()

    def _row(self) -> dict:
        actor_steps, self._actor_since_log = self._actor_since_log, []
        row = super()._row()
        if actor_steps:  # policy_frequency: the actor's losses are means over its own steps
            # torch.stack of tensordicts: a tensordict (TensorDict's __torch_function__); torch types it Tensor
            means = cast(TensorDictBase, torch.stack(cast(list, actor_steps)).mean(dim=0))
            row.update({f"train/{key}": float(cast(torch.Tensor, value)) for key, value in means.items()})
        return row

    def _log_extra(self) -> dict:
        metrics = {"train/lr": self.optimizer.param_groups[1]["lr"]}  # the critic's
        if self.noise is not None:  # sigma, in units of the action half-range
            metrics["train/noise_sigma"] = noise_sigma(self.noise, self.cfg.algo.noise_sigma)
        metrics["train/buffer_size"] = len(self.buffer)
        return metrics

    # ----------------------------------------------------------- checkpoints
    #: ``buffer.write_count`` of the copy in ``<run>/replay_buffer/`` that the live buffer
    #: shares (rows written before it are the same in both); ``None``: a whole copy is due
    buffer_saved_count: int | None = None

    def save(self) -> Path:
        """The replay buffer (``algo.save_buffer``: the rows written since the last save), then
        ``checkpoint.pt`` (atomically). Parameters are checked first: a non-finite step saves nothing."""
        if self.cfg.algo.save_buffer:
            if not self.parameters_finite():
                return super().save()  # raises TrainingDiverged, nothing written
            save_replay_buffer(self.buffer, self.run_dir / BUFFER_DIR, since=self.buffer_saved_count)
            self.buffer_saved_count = self.buffer.write_count
        return super().save()

    def _extra_state(self) -> dict:
        return {
            "exploration": None if self.noise is None else self.noise.state_dict(),
            "update_credit": self.update_credit,
            "critic_updates": self.critic_updates,
            "replay_buffer": {
                "saved": bool(self.cfg.algo.save_buffer),
                "folder": BUFFER_DIR,
                "transitions": len(self.buffer),
                "write_count": self.buffer.write_count,
            },
        }

    def _restore_extra(self, state: dict) -> None:
        if self.noise is not None and state.get("exploration") is not None:
            self.noise.load_state_dict(state["exploration"])
        self.update_credit = state.get("update_credit", 0.0)
        self.critic_updates = state.get("critic_updates", 0)
        info = state.get("replay_buffer") or {}
        if not info.get("saved"):
            return  # an empty buffer: learning_starts transitions before the updates go on
        folder = find_checkpoint(self.cfg.resume).parent / info.get("folder", BUFFER_DIR)
        if not folder.is_dir() and previous_copy(folder).is_dir():
            folder = previous_copy(folder)  # a kill in the middle of a whole copy's swap
        try:
            if not folder.is_dir():
                if not info.get("transitions"):
                    return  # nothing was lost
                raise ReplayBufferError(f"{folder.name}/ is missing")
            shared = load_replay_buffer(self.buffer, folder, write_count=info.get("write_count"))
        except ReplayBufferError as error:
            # algo.buffer_on_resume: refuse in one line (verify), or go on with an empty buffer (refill)
            algo = self.cfg.algo
            line = f"resume = {self.cfg.resume}: {error} (the checkpoint saved {info.get('transitions')} transitions)"
            if algo.get("buffer_on_resume", "verify") != "refill":
                raise ResumeError(
                    f"{line}; {error.fix}, or pass algo.buffer_on_resume=refill to go on with an empty buffer "
                    f"that collects algo.learning_starts ({algo.learning_starts}) transitions before updating again"
                ) from error
            self.buffer.empty()
            self.buffer_saved_count = None  # the next save writes a whole copy over the broken one
            log.warning(
                "%s; algo.buffer_on_resume=refill: going on with an empty replay buffer, "
                "no updates until it holds algo.learning_starts (%d) new transitions",
                line,
                algo.learning_starts,
            )
            return
        # the live buffer shares the copy's rows only when it continues in that folder
        same = shared and folder.resolve() == (self.run_dir / BUFFER_DIR).resolve()
        self.buffer_saved_count = self.buffer.write_count if same else None


def noise_sigma(noise, sigma_init: float) -> float:
    """The current scale of an :func:`~pg_modules.modules.exploration_noise` module: the Gaussian's
    ``sigma``, or ``sigma_init`` times the Ornstein-Uhlenbeck module's annealed ``eps``."""
    if isinstance(noise, AdditiveGaussianModule):
        return float(noise.sigma)
    return sigma_init * float(noise.module[-1].eps)

"""Off-policy trainer: DDPG (``algo=ddpg``) from a replay buffer, on the shared trainer skeleton.

Each batch of ``env.num_envs x collector.steps_per_env`` frames from TorchRL's
:class:`~torchrl.collectors.Collector` (the deterministic actor plus exploration noise,
:func:`~pg_modules.modules.exploration_policy`; uniform random actions for the first
``algo.init_random_frames`` frames, the collector's ``init_random_frames``) goes into a
:class:`~torchrl.data.TensorDictReplayBuffer` (``algo.buffer_size`` transitions in a
``LazyTensorStorage`` in memory, or a ``LazyMemmapStorage`` on disk with
``algo.buffer_storage=disk``; only the entries the loss reads are stored). Once the buffer holds
more than ``algo.learning_starts`` transitions, every collected frame earns ``algo.updates_per_frame``
gradient steps (the update-to-data ratio), each on ``algo.batch_size`` transitions sampled
uniformly, followed by a Polyak update of the target networks
(:class:`pg_modules.objectives.SoftUpdate`: TorchRL's, fused; ``algo.tau``). The Gaussian noise (or the
Ornstein-Uhlenbeck process's scale) anneals over ``algo.noise_annealing_frames``.

Run folder, seeding, logging, the progress bar, deterministic evaluation, checkpoints, resume
and their validation are :class:`~pg_modules.trainers.base.Trainer`'s, as for the on-policy
trainer, training rows too (every ``logger.interval_frames`` frames, the means over the updates
in between).

Checkpoints: ``checkpoint.pt`` holds the weights (target networks included), the optimizer,
the exploration noise's annealed scale, the counters and the update credit. With
``algo.save_buffer=true`` (the default) the replay buffer is saved beside it, in
``<run folder>/replay_buffer/`` (:func:`save_replay_buffer`: a memory-mapped copy of the storage,
TensorDict's memmap format, and ``buffer.json`` with the writer's cursor and written count), and
a resume loads it and goes on updating at once, as if never stopped. The copy is incremental:
each save writes only the transitions written since the last one (a checkpoint of a 1M buffer
every 50k frames writes 50k rows, not 1M), then ``buffer.json`` atomically; the first save (or
one after the buffer's size or entries changed) writes a whole copy into a temporary folder and
swaps it in. The copy on disk changes only in a save, so a failed (non-finite) update or a kill
between saves leaves it as the last save wrote it; a resume takes the checkpoint's written
count (a kill between the buffer's save and ``checkpoint.pt``'s leaves the buffer ahead: the
rows past the checkpoint are ignored, or, once the ring buffer has wrapped, stand in for the
older rows they overwrote). With ``algo.save_buffer=false`` (or no buffer folder
in the resumed run) a resume starts from an empty buffer: it collects ``algo.learning_starts``
transitions with the current policy and noise (the uniform random start is not repeated)
before updating again.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path
from typing import cast

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.collectors import Collector
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import AdditiveGaussianModule

from pg_modules.envs import make_env
from pg_modules.modules import exploration_noise, noisy_collection_policy
from pg_modules.objectives import SoftUpdate
from pg_modules.objectives.factory import build_loss, build_model
from pg_modules.trainers import collectors
from pg_modules.trainers.base import Trainer
from pg_modules.trainers.common import find_checkpoint, make_optimizer
from pg_modules.trainers.on_policy import _device_less_env
from pg_modules.utils import atomic_write_text, fsync_path

__all__ = [
    "OffPolicyTrainer",
    "BUFFER_DIR",
    "BUFFER_STORAGES",
    "make_replay_buffer",
    "save_replay_buffer",
    "load_replay_buffer",
    "noise_sigma",
]

#: the replay buffer's folder in a run folder (``algo.save_buffer``)
BUFFER_DIR = "replay_buffer"
#: ``algo.buffer_storage``: TorchRL's storage in memory or memory-mapped on disk
BUFFER_STORAGES = ("memory", "disk")


class OffPolicyTrainer(Trainer):
    """Trains ``algo=ddpg`` from a full run config (module docstring).

    Example:
        >>> import tempfile
        >>> from hydra import compose, initialize_config_dir
        >>> from pg_modules.config import CONF_DIR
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
                return super().save()  # raises NonFiniteLossError, nothing written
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
        folder = find_checkpoint(self.cfg.resume).parent / info.get("folder", BUFFER_DIR)
        if info.get("saved") and (folder.is_dir() or _old(folder).is_dir()):
            folder = folder if folder.is_dir() else _old(folder)
            shared = load_replay_buffer(self.buffer, folder, write_count=info.get("write_count"))
            # the live buffer shares the copy's rows only when it continues in that folder
            same = shared and folder.resolve() == (self.run_dir / BUFFER_DIR).resolve()
            self.buffer_saved_count = self.buffer.write_count if same else None


def noise_sigma(noise, sigma_init: float) -> float:
    """The current scale of an :func:`~pg_modules.modules.exploration_noise` module: the Gaussian's
    ``sigma``, or ``sigma_init`` times the Ornstein-Uhlenbeck module's annealed ``eps``."""
    if isinstance(noise, AdditiveGaussianModule):
        return float(noise.sigma)
    return sigma_init * float(noise.module[-1].eps)


def make_replay_buffer(algo, device) -> TensorDictReplayBuffer:
    """``algo.buffer_size`` transitions, uniform sampling of ``algo.batch_size``: in memory
    (``LazyTensorStorage``) or memory-mapped on disk (``LazyMemmapStorage`` in ``algo.buffer_dir``,
    a temporary folder when ``null``) per ``algo.buffer_storage``."""
    if algo.buffer_storage == "disk":
        storage = LazyMemmapStorage(algo.buffer_size, scratch_dir=algo.buffer_dir, device=device)
    else:
        storage = LazyTensorStorage(algo.buffer_size, device=device)
    return TensorDictReplayBuffer(storage=storage, batch_size=algo.batch_size)


def _old(folder: Path) -> Path:
    return folder.with_name(f".{folder.name}-old")


#: the saved buffer's counters, beside its memory-mapped storage
BUFFER_META = "buffer.json"


def _counters(buffer) -> dict:
    writer = buffer._writer
    return {
        "format": 1,
        "capacity": buffer._storage.max_size,
        "write_count": int(writer._write_count),
        "cursor": int(writer._cursor),
        "len": len(buffer),
    }


def _write_meta(folder: Path, meta: dict) -> None:
    atomic_write_text(folder / BUFFER_META, json.dumps(meta) + "\n")


def _read_meta(folder: Path) -> dict | None:
    try:
        return json.loads((folder / BUFFER_META).read_text())
    except (OSError, ValueError):
        return None


def save_replay_buffer(buffer: TensorDictReplayBuffer, folder: str | Path, since: int | None = None) -> Path:
    """Save ``buffer`` (a round-robin :class:`~torchrl.data.TensorDictReplayBuffer`) into
    ``folder``: ``storage/`` (TensorDict memmaps of the whole capacity) and ``buffer.json``
    (capacity, written count, cursor, length).

    ``since``: the ``write_count`` up to which the copy in ``folder`` already holds the buffer's
    rows: only the rows written after it go to disk (in place), then ``buffer.json`` is replaced
    atomically. ``None`` (or a copy of another capacity or entries): a whole copy, written into a
    temporary folder and swapped in (a crash leaves the previous copy, as ``.<name>-old`` at
    worst, which a resume also reads).

    Example:
        >>> import tempfile
        >>> from torchrl.data import LazyTensorStorage
        >>> buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(8))
        >>> _ = buffer.extend(TensorDict({"x": torch.arange(5.0)}, [5]))
        >>> folder = save_replay_buffer(buffer, Path(tempfile.mkdtemp()) / "rb")
        >>> _ = buffer.extend(TensorDict({"x": torch.arange(5.0, 9.0)}, [4]))
        >>> _ = save_replay_buffer(buffer, folder, since=5)  # rows 5, 6, 7 and 0 only
        >>> copy = TensorDictReplayBuffer(storage=LazyTensorStorage(8))
        >>> load_replay_buffer(copy, folder), copy.write_count, copy.storage[:8]["x"].tolist()
        (True, 9, [8.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    """
    folder = Path(folder)
    meta = _counters(buffer)
    storage = buffer._storage
    live = storage._storage if storage.initialized else None
    saved = _read_meta(folder)
    incremental = (
        since is not None
        and live is not None
        and saved is not None
        and saved.get("format") == 1
        and saved["capacity"] == meta["capacity"]
        and since <= meta["write_count"]
        and (folder / "storage").is_dir()
    )
    if incremental:
        assert live is not None  # incremental: a live storage
        copy = TensorDict.load_memmap(folder / "storage")
        incremental = set(copy.keys(True, True)) == set(live.keys(True, True))
    if incremental:
        assert live is not None  # incremental: a live storage
        new = meta["write_count"] - since
        if new:
            capacity = meta["capacity"]
            if new >= capacity:
                index = torch.arange(capacity)
            else:
                index = (torch.arange(new) + since % capacity) % capacity
            copy[index] = live[index]
            _fsync_memmaps(folder / "storage")
        _write_meta(folder, meta)
        return folder
    tmp, old = folder.with_name(f".{folder.name}-tmp"), _old(folder)
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    if live is not None:
        copy = live.memmap_like(tmp / "storage")
        if meta["len"]:
            copy[: meta["len"]] = live[: meta["len"]]
        _fsync_memmaps(tmp / "storage")
    _write_meta(tmp, meta)
    if folder.exists():
        shutil.rmtree(old, ignore_errors=True)
        os.replace(folder, old)
    os.replace(tmp, folder)
    shutil.rmtree(old, ignore_errors=True)
    return folder


def _fsync_memmaps(folder: Path) -> None:
    for path in folder.rglob("*.memmap"):
        fsync_path(path)


def load_replay_buffer(buffer: TensorDictReplayBuffer, folder: str | Path, write_count: int | None = None) -> bool:
    """Fill the empty ``buffer`` from a :func:`save_replay_buffer` copy in ``folder`` (or one of
    TorchRL's ``ReplayBuffer.dumps``, the format of earlier checkpoints). ``write_count``: the
    checkpoint's, where the copy went on past it (a kill between the two saves). Returns whether
    the buffer now holds the copy slot for slot (the same capacity: later saves can be
    incremental); a buffer of another capacity gets the newest rows, oldest first."""
    folder = Path(folder)
    meta = _read_meta(folder)
    if meta is None:  # TorchRL's dumps (storage/, writer/, sampler/)
        buffer.loads(str(folder))
        return False
    count = meta["write_count"] if write_count is None else min(write_count, meta["write_count"])
    capacity = meta["capacity"]
    rows = min(count, capacity)
    if not rows:
        return buffer._storage.max_size == capacity
    copy = TensorDict.load_memmap(folder / "storage")
    if buffer._storage.max_size == capacity:
        buffer.extend(copy[:rows].clone())  # slot i of the copy into slot i
        buffer._writer._cursor = count % capacity
        buffer._writer._write_count = count
        return True
    cursor = count % capacity
    order = torch.arange(rows) if count <= capacity else (torch.arange(capacity) + cursor) % capacity
    buffer.extend(copy[order].clone())
    return False

"""On-policy trainer: REINFORCE, A2C, online actor-critic, Q actor-critic and PPO in one loop.

Design note: the loop is our own, not :class:`torchrl.trainers.Trainer` with hooks.
The whole algorithm fits in :meth:`OnPolicyTrainer.train` (collect, update, evaluate,
checkpoint) and reads top to bottom like CleanRL; TorchRL's Trainer would spread the
same steps over half a dozen registered hooks.

Batches come from TorchRL's :class:`~torchrl.collectors.Collector` in one of two
modes (``collector.mode``), the only difference between the algorithms' loops:

* ``episodes``: whole episodes (``Collector(trajs_per_batch=..., traj_format="cat")``),
  contiguous along one dimension, unfinished episodes held back for the next batch
  (REINFORCE's Monte-Carlo returns need them whole);
* ``steps``: ``env.num_envs x collector.steps_per_env`` frames, shaped ``[envs, time]``
  (A2C's n-step batches, online actor-critic with one step, PPO's rollouts).

An update is one gradient step on the batch (the loss computes its own advantage),
or, for the algorithms of :data:`~pg_modules.objectives.factory.EPOCH_ALGOS` (PPO: ``algo.epochs``,
``algo.minibatch_size``), the advantage is
computed once on the batch and the loss runs on minibatches drawn without
replacement from a TorchRL replay buffer, ``epochs`` times over.
"""

from __future__ import annotations

import math
import random
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement

from pg_modules.envs import make_env, make_eval_env
from pg_modules.envs.normalization import load_normalization_state_dict, normalization_state_dict
from pg_modules.modules.actors import collection_policy
from pg_modules.objectives import total_loss
from pg_modules.objectives.factory import EPOCH_ALGOS, build_loss, build_model, model_precision
from pg_modules.trainers.common import (
    LOG_NAME,
    NonFiniteLossError,
    ResumeError,
    RunLogger,
    evaluate,
    load_checkpoint,
    make_optimizer,
    resolve_device,
    rng_state,
    save_checkpoint,
    set_rng_state,
)

__all__ = ["OnPolicyTrainer"]

#: loss buffers that hold config values (not learned state): a resume takes them from its config
CONFIG_BUFFERS = ("entropy_coeff", "critic_coeff", "clip_epsilon", "gamma", "lmbda")
#: Karpathy's running reward: ``0.99 * running + 0.01 * episode_reward``
RUNNING_REWARD_DECAY = 0.99


class OnPolicyTrainer:
    """Trains an on-policy algorithm (``algo=reinforce|a2c|online_ac|qac|ppo``) from a full run config.

    Example:
        >>> import tempfile
        >>> from pathlib import Path
        >>> from hydra import compose, initialize_config_dir
        >>> conf = str(Path(__file__).resolve().parents[2] / "conf")
        >>> with initialize_config_dir(config_dir=conf, version_base=None):
        ...     cfg = compose("config", overrides=["total_frames=600", "env.num_envs=2", "eval.episodes=1",
        ...                                        "collector.episodes_per_batch=2", "logger.progress_bar=false"])
        >>> result = OnPolicyTrainer(cfg, tempfile.mkdtemp()).train()  # doctest: +ELLIPSIS
        [eval] ...
        >>> result["frames"] >= 600
        True
    """

    def __init__(self, cfg: DictConfig, run_dir: str | Path):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        if not cfg.resume and (self.run_dir / LOG_NAME).exists():
            # TorchRL's CSV logger appends: a fresh run would mix its curve with the old one's
            raise ResumeError(
                f"run folder {self.run_dir} already holds a run's logs: continue it with "
                f"resume={self.run_dir}, or choose another hydra.run.dir"
            )
        self.device = resolve_device(cfg.device)
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        np.random.seed(cfg.seed)
        random.seed(cfg.seed)

        # fixed-length batches on the CPU from our lean gym env: a device-less env (CPU tensors),
        # so that the collector skips its per-step casts to the storing device (+~10% collector
        # steps/s, benchmarks/env_step_rate.py; about -0.2 ms per 40-frame A2C batch on CartPole)
        self.env = make_env(cfg.env, seed=cfg.seed, device=None if _device_less_env(cfg, self.device) else "cpu")
        # a resume keeps the checkpoint's precision under precision=auto (the wrapped networks'
        # parameter names depend on it; auto may resolve otherwise on another machine)
        saved = load_checkpoint(cfg.resume, map_location=self.device) if cfg.resume else None
        self.precision = _run_precision(cfg, self.device, saved)
        actor, critic = build_model(cfg, self.env, self.device, self.precision)
        self.actor = actor.to(self.device)
        self.loss = build_loss(cfg.algo, self.actor, critic.to(self.device) if critic is not None else None).to(self.device)
        self.parameters = list(self.loss.parameters())
        self.optimizer = make_optimizer(cfg.optim, self.parameters)
        self.max_grad_norm = cfg.optim.max_grad_norm or math.inf
        self.anneal_lr = cfg.optim.anneal_lr  # read once: an OmegaConf lookup per update costs ~50 us
        # env.reward_clipping (Atari): the losses see sign(reward); logs and evaluation the raw score
        self.reward_clipping = bool(cfg.env.get("reward_clipping", False))
        self.minibatches = None  # PPO-style updates: a buffer to draw minibatches from
        if cfg.algo.name in EPOCH_ALGOS:
            self.epochs, self.minibatch_size = cfg.algo.epochs, cfg.algo.minibatch_size
            self.minibatches = ReplayBuffer(
                storage=LazyTensorStorage(self.frames_per_batch, device=self.device),
                sampler=SamplerWithoutReplacement(),
                batch_size=self.minibatch_size,
            )
        self._eval_env = None

        self.frames = 0  # env frames collected over the whole run, resumes included
        self.updates = 0
        self.running_reward: float | None = None
        self.last_eval: float | None = None
        self.last_eval_frames: int | None = None
        self.solved_at: int | None = None
        self.wall_time = 0.0  # seconds of training over the whole run, resumes included (logged)
        if saved is not None:
            self._restore(saved)
        self.next_eval = _next_multiple(self.frames, cfg.eval.interval_frames)
        self.next_checkpoint = _next_multiple(self.frames, cfg.checkpoint.interval_frames)

        # seeded before the collector takes its first reset (a resume continues on a new stream)
        self.env.set_seed(cfg.seed + self.frames)
        # a critic bootstraps from ("next", "observation"); with reward normalisation, which scales
        # ("next", "reward"), raw episode totals come from ("next", "episode_reward")
        keep_next = critic is not None or cfg.env.get("normalize_rewards", False)
        # the collector samples with a lean stand-in of a categorical actor (its parameters, the
        # same draws; ~+20% steps/s on CartPole A2C, see CategoricalSampler); else the actor itself
        self.collection_policy = collection_policy(self.actor)
        self.collector = make_collector(cfg, self.env, self.collection_policy, self.device, keep_next)

    @property
    def frames_per_batch(self) -> int:
        """Frames of one batch in ``collector.mode=steps`` (the only mode of the epoch algorithms)."""
        return self.cfg.env.num_envs * self.cfg.collector.steps_per_env

    # ------------------------------------------------------------------ loop
    def train(self) -> dict:
        """Run until ``total_frames`` (or the env's ``solved_reward`` when ``eval.stop_when_solved``)."""
        cfg = self.cfg
        total_frames, stop_when_solved = cfg.total_frames, cfg.eval.stop_when_solved
        logger = RunLogger(self.run_dir, cfg.total_frames, self.frames, progress_bar=cfg.logger.progress_bar)
        frames_before = self.frames
        collector_frames = 0
        start = time.perf_counter()
        wall_time_before = self.wall_time
        fps = 0.0  # frames/s up to the last update (the final evaluation and save excluded)
        try:
            # a resumed run that already reached its budget only re-evaluates and saves
            for batch in self.collector if self.frames < total_frames else ():
                frames_before_batch = self.frames
                # the collector's own count includes steps of episodes still in flight
                collector_frames_now = self.collector._frames
                self.frames += collector_frames_now - collector_frames
                collector_frames = collector_frames_now
                metrics = self._update(batch, frames_before_batch)
                elapsed = time.perf_counter() - start
                fps = (self.frames - frames_before) / elapsed
                self.wall_time = wall_time_before + elapsed
                metrics["train/fps"] = fps
                metrics["train/wall_time"] = self.wall_time
                logger.log(metrics, self.frames)
                logger.progress(
                    self.frames,
                    reward=metrics.get("train/episode_reward"),
                    running=self.running_reward,
                    eval=self.last_eval,
                    fps=fps,
                )
                if self.frames >= self.next_eval:
                    self._evaluate(logger)
                if self.frames >= self.next_checkpoint:
                    self.save()
                    self.next_checkpoint = _next_multiple(self.frames, cfg.checkpoint.interval_frames)
                # a resumed run that was solved before goes on: only a new solve stops it
                solved_now = self.solved_at is not None and self.solved_at > frames_before
                if self.frames >= total_frames or (stop_when_solved and solved_now):
                    break
            if self.last_eval_frames != self.frames:  # always report the final policy
                self._evaluate(logger)
            self.save()
        finally:
            self.collector.shutdown()
            if self._eval_env is not None:
                self._eval_env.close()
            logger.plot(title=f"{cfg.algo.name} on {cfg.env.name} (seed {cfg.seed})")
            logger.close()
        return {
            "frames": self.frames,
            "updates": self.updates,
            "eval_reward": self.last_eval,
            "running_reward": self.running_reward,
            "solved_at": self.solved_at,
            "fps": fps,
        }

    def _update(self, batch: TensorDictBase, frames_before_batch: int) -> dict:
        self._anneal_learning_rate(frames_before_batch)
        raw_reward = batch.get(("next", "reward"))
        if self.reward_clipping:
            batch.set(("next", "reward"), raw_reward.sign())
        if self.minibatches is None:
            losses, grad_norm = self._gradient_step(batch)
        else:
            # PPO: advantage and value target once for the batch (TorchRL's losses use them
            # when present), then `epochs` passes over shuffled minibatches
            with torch.no_grad():
                self.loss.value_estimator(batch)
            self.minibatches.empty()
            self.minibatches.extend(batch.reshape(-1))
            steps = []
            for _ in range(self.epochs * math.ceil(batch.numel() / self.minibatch_size)):
                steps.append(self._gradient_step(self.minibatches.sample()))
            losses = torch.stack([step[0] for step in steps]).mean(dim=0)  # averaged over the gradient steps
            grad_norm = torch.stack([step[1] for step in steps]).mean()
        if self.collector.policy is not self.collection_policy:  # a copy (another device): send it the new weights
            self.collector.update_policy_weights_()
        self.updates += 1

        metrics = {f"train/{key}": float(value.detach()) for key, value in losses.items()}
        metrics["train/grad_norm"] = float(grad_norm)
        metrics["train/lr"] = self.optimizer.param_groups[0]["lr"]
        # episode totals (raw rewards) at the episodes' ends: done, or game_over where an Atari env
        # ends training episodes at each lost life; compact_obs keeps only the root entries
        done = batch.get(("next", "game_over"), None)
        done = (batch.get(("next", "done")) if done is None else done).squeeze(-1)
        totals = batch.get(("next", "episode_reward"), None)
        if totals is None:
            totals = batch.get("episode_reward") + raw_reward
        episode_rewards = totals[done].squeeze(-1).tolist()
        if episode_rewards:
            for reward in episode_rewards:
                self.running_reward = (
                    reward
                    if self.running_reward is None
                    else RUNNING_REWARD_DECAY * self.running_reward + (1 - RUNNING_REWARD_DECAY) * reward
                )
            metrics["train/episode_reward"] = float(np.mean(episode_rewards))
            metrics["train/episode_length"] = float(batch.get("step_count")[done].float().mean() + 1)
            metrics["train/running_reward"] = self.running_reward
            metrics["train/episodes"] = len(episode_rewards)
        return metrics

    def _gradient_step(self, batch: TensorDictBase) -> tuple[TensorDictBase, torch.Tensor]:
        losses = self.loss(batch)
        loss = total_loss(losses)
        if not torch.isfinite(loss):
            parts = ", ".join(f"{key}={float(value.detach().float().mean()):.4g}" for key, value in losses.items())
            raise NonFiniteLossError(
                f"non-finite loss at frame {self.frames} ({parts}); "
                f"nothing was stepped and the last checkpoint in {self.run_dir} is kept"
            )
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.parameters, self.max_grad_norm)
        self.optimizer.step()
        return losses.detach(), grad_norm.detach()

    def _anneal_learning_rate(self, frames_before_batch: int) -> None:
        """``optim.anneal_lr``: the learning rate falls linearly towards 0 at ``total_frames``
        (CleanRL's rule: the first batch is trained with the full rate)."""
        if self.anneal_lr:
            remaining = max(0.0, 1.0 - frames_before_batch / self.cfg.total_frames)
            for group in self.optimizer.param_groups:
                group["lr"] = self.cfg.optim.lr * remaining

    def _evaluate(self, logger: RunLogger) -> None:
        cfg = self.cfg
        if self._eval_env is None:
            self._eval_env = make_eval_env(cfg.env, self.env, seed=cfg.seed + 1_000_003, num_envs=cfg.eval.episodes)
        self.actor.eval()
        rewards = evaluate(self._eval_env, self.actor, cfg.eval.max_steps)
        self.actor.train()
        self.last_eval, spread = float(rewards.mean()), float(rewards.std(correction=0))
        self.last_eval_frames = self.frames
        logger.log(
            {"eval/reward_mean": self.last_eval, "eval/reward_std": spread, "eval/wall_time": self.wall_time}, self.frames
        )
        logger.write(f"[eval] frames {self.frames}: reward {self.last_eval:.2f} +- {spread:.2f}")
        solved = cfg.env.get("solved_reward")
        if solved is not None and self.last_eval >= solved and self.solved_at is None:
            self.solved_at = self.frames
            logger.write(f"[eval] solved (>= {solved}) at {self.frames} frames")
        self.next_eval = _next_multiple(self.frames, cfg.eval.interval_frames)
        logger.plot(title=f"{cfg.algo.name} on {cfg.env.name} (seed {cfg.seed})")

    # ----------------------------------------------------------- checkpoints
    def state_dict(self) -> dict:
        return {
            "loss": self.loss.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "normalization": normalization_state_dict(self.env),
            "frames": self.frames,
            "updates": self.updates,
            "running_reward": self.running_reward,
            "last_eval": self.last_eval,
            "last_eval_frames": self.last_eval_frames,
            "solved_at": self.solved_at,
            "wall_time": self.wall_time,
            "precision": str(self.precision).removeprefix("torch."),
            "rng": rng_state(),
            "config": OmegaConf.to_container(self.cfg, resolve=True),
        }

    def save(self) -> Path:
        """Atomically write ``<run_dir>/checkpoint.pt``."""
        return save_checkpoint(self.state_dict(), self.run_dir)

    def _restore(self, state: dict) -> None:
        saved = state["config"]
        for group in ("algo", "env", "network", "head", "optim"):
            if saved[group]["name"] != self.cfg[group]["name"]:
                raise ResumeError(
                    f"resume = {self.cfg.resume}: the checkpoint was trained with {group}={saved[group]['name']}, "
                    f"this run asks for {group}={self.cfg[group]['name']}"
                )
        # the run's config is authoritative for hyperparameters the loss and optimizer also
        # keep in their state (resume=... algo.entropy_coeff=0.01 optim.lr=1e-4 means what it says)
        configured = {
            key: value.clone()
            for key, value in self.loss.state_dict().items()
            if key.rsplit(".", 1)[-1] in CONFIG_BUFFERS
        }
        try:
            self.loss.load_state_dict(state["loss"])
            self.optimizer.load_state_dict(state["optimizer"])
        except (RuntimeError, ValueError, KeyError) as error:
            first_line = str(error).strip().splitlines()[0]
            raise ResumeError(
                f"resume = {self.cfg.resume}: the checkpoint does not fit this run's model or optimizer "
                f"(changed network, head, baseline or optimizer?): {first_line}"
            ) from error
        self.loss.load_state_dict(configured, strict=False)
        for group in self.optimizer.param_groups:
            group["lr"] = self.cfg.optim.lr
        try:
            load_normalization_state_dict(self.env, state.get("normalization", {}))
        except KeyError as error:
            raise ResumeError(
                f"resume = {self.cfg.resume}: the checkpoint's observation/reward normalisation does not fit "
                f"this run's env.normalize_* settings: {error}"
            ) from error
        self.frames = state["frames"]
        self.updates = state["updates"]
        self.running_reward = state["running_reward"]
        self.last_eval = state["last_eval"]
        self.last_eval_frames = state["last_eval_frames"]
        self.solved_at = state["solved_at"]
        self.wall_time = state.get("wall_time", 0.0)
        set_rng_state(state["rng"])


def _run_precision(cfg, device: torch.device, saved: dict | None) -> torch.dtype:
    """The networks' dtype: the checkpoint's when resuming under ``precision=auto``; an explicit
    ``precision`` must match the checkpoint's (else :class:`ResumeError`)."""
    precision = model_precision(cfg, device)
    trained = None if saved is None else saved.get("precision")
    if trained is None or str(precision).removeprefix("torch.") == trained:
        return precision
    if cfg.precision == "auto":
        return getattr(torch, trained)
    raise ResumeError(
        f"resume = {cfg.resume}: the checkpoint's networks computed in {trained}, this run asks for "
        f"precision={cfg.precision}: resume with precision={trained} or precision=auto"
    )


def _device_less_env(cfg, device: torch.device) -> bool:
    """Whether the training env can be device-less: ``collector.mode=steps`` on the CPU with a
    lean env (``env.backend=gym`` or ``atari``) and no normalisation transforms."""
    return (
        cfg.collector.mode == "steps"
        and device.type == "cpu"
        and cfg.env.backend in ("gym", "atari")
        and not any(cfg.env.get(key, False) for key in ("normalize_observations", "normalize_rewards"))
    )


def make_collector(cfg, env, policy, device, store_next_observation: bool) -> Collector:
    """TorchRL's Collector in the mode of ``cfg.collector.mode`` (see the module docstring).

    A device-less ``env`` (``env.device is None``, CPU tensors) gets a collector without
    devices: no per-step casts (see :func:`_device_less_env`)."""
    devices = (
        dict(policy_device=device, storing_device=device, env_device="cpu")
        if env.device is not None
        else {}
    )
    options = dict(
        total_frames=-1,
        **devices,
        auto_register_policy_transforms=False,
        # when nothing reads ("next", "observation") (no critic), don't store it twice
        compact_obs=not store_next_observation,
    )
    if cfg.collector.mode == "episodes":
        return Collector(
            env,
            policy,
            frames_per_batch=cfg.collector.frames_per_batch,
            trajs_per_batch=cfg.collector.episodes_per_batch,
            traj_format="cat",
            **options,
        )
    # fixed-length batches need no trajectory ids, and each batch is used up before the next
    # one is collected, so the collector may refill the same tensordict (about +40% steps/s
    # on CartPole's 40-frame batches, benchmarks/env_step_rate.py)
    return Collector(
        env,
        policy,
        frames_per_batch=cfg.env.num_envs * cfg.collector.steps_per_env,
        track_traj_ids=False,
        return_same_td=True,
        **options,
    )


def _next_multiple(frames: int, interval: int) -> float:
    """The first multiple of ``interval`` above ``frames`` (never, for interval 0)."""
    if not interval:
        return math.inf
    return (frames // interval + 1) * interval

"""The trainer skeleton every algorithm shares: run folder, seeding, checkpoints, logging, evaluation.

:class:`Trainer` owns what does not depend on how batches are turned into updates:

* construction (:meth:`Trainer.__init__`): the run-folder check (a fresh run refuses a folder
  with logs), device and threads, seeding, the env, the checkpoint of ``resume=`` (read once:
  its precision decides the networks'), the counters, and the collector, seeded with
  ``seed + frames`` before its first reset;
* the loop (:meth:`Trainer.train`): collect a batch, count its frames, hand it to
  :meth:`Trainer._update` (the subclass's algorithm), then the shared bookkeeping: frames/s and
  training wall time, CSV rows and the progress bar (every ``logger.interval_frames``: the
  means over the gradient steps and episodes since the last row, :meth:`Trainer._row`),
  deterministic evaluation every ``eval.interval_frames``,
  an atomic checkpoint every ``checkpoint.interval_frames`` (the last ``checkpoint.keep``
  kept), the stop at ``total_frames``, at a new solve or at SIGINT / SIGTERM (the batch ends, a
  checkpoint is written, :class:`~pg_modules.app.trainers.errors.TrainingInterrupted`); the final
  evaluation and save; the collector and eval env closed, the curve drawn;
* the pieces updates share: :meth:`Trainer._gradient_step` (non-finite loss and gradient
  checks, clipping, optimizer step), the learning-rate schedule, the episode statistics of a
  batch; after each batch's updates the parameters are checked finite
  (:meth:`Trainer._check_parameters`), and :meth:`Trainer.save` never writes non-finite ones:
  a :class:`~pg_modules.app.trainers.errors.TrainingDiverged` names the frame, the update, the
  loss terms and the parameter, and leaves the last checkpoint as it was;
* checkpoints (:meth:`Trainer.state_dict`, :meth:`Trainer._restore`): weights, optimizer,
  normalisation statistics, counters, RNG (torch, CUDA, numpy, Python) and the config, plus the
  subclass's :meth:`Trainer._extra_state`; a resume refuses another algo, env, network, head or
  optimizer, takes hyperparameters (learning rates, coefficients) from its own config, and cuts
  the run folder's CSV logs back to the checkpoint's frame (:func:`~pg_modules.app.trainers.resume.cut_logs`).
  The envs are not restored: the collector starts new episodes, seeded with ``seed + frames``.

Subclasses: :class:`~pg_modules.app.trainers.on_policy.OnPolicyTrainer` and
:class:`~pg_modules.app.trainers.off_policy.OffPolicyTrainer`. They implement :meth:`Trainer._build`
(networks, loss, optimizer), :meth:`Trainer._make_collector` and :meth:`Trainer._update`, and
may override :meth:`Trainer._make_env`.
"""

from __future__ import annotations

import logging
import math
import random
import signal
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.envs import ExplorationType, set_exploration_type

from pg_modules.app.builders.envs import make_env, make_eval_env
from pg_modules.app.builders.precision import precision_choice
from pg_modules.app.builders.threads import collection_threads, set_threads, threads_choice
from pg_modules.app.config import ConfigError
from pg_modules.app.process_settings import process_note
from pg_modules.app.run_folder import CHECKPOINT_NAME, LOGS_FOLDER, first_line, resume_override
from pg_modules.app.trainers.checkpoint import (
    check_finite_weights,
    checkpoint_files,
    find_checkpoint,
    load_checkpoint,
    make_latest,
    save_checkpoint,
)
from pg_modules.app.trainers.collectors import CollectionStopped, frames_collected, frames_per_batch
from pg_modules.app.trainers.device import resolve_device
from pg_modules.app.trainers.errors import ResumeError, TrainingDiverged, TrainingInterrupted
from pg_modules.app.trainers.evaluation import evaluate
from pg_modules.app.trainers.optim import clip_grad_norm, flat_optimizer_state
from pg_modules.app.trainers.preflight import check_env_fits, check_memory, env_field, observations_of
from pg_modules.app.trainers.resume import cut_logs
from pg_modules.app.trainers.rng import rng_state, set_rng_state
from pg_modules.app.trainers.run_logger import RunLogger
from pg_modules.envs.normalization import load_normalization_state_dict, normalization_state_dict
from pg_modules.modules.precision import machine_line
from pg_modules.objectives import total_loss

if TYPE_CHECKING:
    from tensordict.nn import TensorDictModule
    from torchrl.objectives import LossModule

__all__ = ["Trainer", "CONFIG_BUFFERS", "RUNNING_REWARD_DECAY", "next_multiple"]

#: loss buffers that hold config values (not learned state): a resume takes them from its config
CONFIG_BUFFERS = ("entropy_coeff", "critic_coeff", "clip_epsilon", "gamma", "lmbda")
#: Karpathy's running reward: ``0.99 * running + 0.01 * episode_reward``
RUNNING_REWARD_DECAY = 0.99
#: a run stops as diverging once its parameters' norm grows this many times over its start's
DIVERGENCE_GROWTH = 1e4


class Trainer:
    """Base of the trainers: everything around the algorithm's update (module docstring).

    Attributes a subclass's :meth:`_build` sets: ``actor`` (evaluated deterministically),
    ``loss``, ``optimizer``, ``parameters`` (clipped together). The ones the base sets:
    ``cfg``, ``run_dir``, ``device``, ``env``, ``precision``, ``collector``, the counters
    ``frames`` (env frames over the whole run, resumes included), ``updates``,
    ``running_reward``, ``last_eval``, ``last_eval_frames``, ``solved_at``, ``wall_time``.
    """

    #: config groups whose choice a resume must keep
    RESUME_GROUPS = ("algo", "env", "network", "head", "optim")
    next_log = 0
    _stop_signal: int | None = None
    _stop_at_budget = False
    _frames_left = 0
    #: a fresh run in the folder of one that never saved a checkpoint: its logs are cut at the start
    _start_over = False
    #: the parameters' one contiguous buffer (:func:`~pg_modules.app.trainers.optim.flatten_parameters`)
    #: where the subclass made one; ``parameters`` and the optimizer then hold it alone
    flat_parameters: torch.nn.Parameter | None = None
    # set by the subclass's _build
    actor: TensorDictModule
    loss: LossModule
    optimizer: torch.optim.Optimizer
    parameters: list[torch.nn.Parameter]

    def __init__(self, cfg: DictConfig, run_dir: str | Path):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        if not cfg.resume and (self.run_dir / LOGS_FOLDER).exists():
            if (self.run_dir / CHECKPOINT_NAME).exists() or checkpoint_files(self.run_dir):
                # TorchRL's CSV logger appends: a fresh run would mix its curve with the old one's
                raise ResumeError(
                    f"run folder {self.run_dir} already holds a run's logs: continue it with "
                    f"{resume_override(self.run_dir)}, or choose another hydra.run.dir"
                )
            # a run that ended before its first checkpoint (killed while writing it, say): nothing to
            # go on from; its logs go once this run has passed its checks (train())
            logging.getLogger("pg_modules").warning(
                "run folder %s holds the logs of a run that stopped before its first checkpoint: starting it over", self.run_dir
            )
            self._start_over = True
        self.device = resolve_device_and_threads(cfg)
        torch.manual_seed(cfg.seed)
        np.random.seed(cfg.seed)
        random.seed(cfg.seed)

        try:
            self.env = self._make_env()
        except NotImplementedError as error:  # a space the env backend cannot hold (a Tuple, say)
            field, name = env_field(cfg)
            raise ConfigError(f"{field} = {name!r}: {error}") from None
        check_env_fits(cfg, self.env)
        check_memory(cfg, self.env, self.device)
        # a resume keeps the checkpoint's precision under precision=auto (the wrapped networks'
        # parameter names depend on it; auto may resolve otherwise on another machine)
        saved = load_checkpoint(cfg.resume, map_location=self.device) if cfg.resume else None
        # threads=auto times the network with 1 and with every usable core; precision=auto then times it with those threads
        self.threads_note = threads_choice(cfg, self.env, self.device).note
        # collector.threads: torch's threads while collecting (auto: 1 for env=pong, whose games the ALE's threads step)
        self.update_threads = torch.get_num_threads()
        self.collection_threads = collection_threads(cfg, self.device, self.update_threads)
        if self.collection_threads != self.update_threads:
            self.threads_note += (
                f"; collection: collector.threads={cfg.collector.get('threads', 'auto')}: {self.collection_threads}"
            )
        self.threads_note += f"; {process_note()}"  # train.py's OpenMP wait and malloc thresholds
        self.precision, self.precision_note = run_precision(cfg, self.env, self.device, saved)
        self._build()
        try:
            self._act_once()
        except (ValueError, RuntimeError) as error:  # a network the env's observations do not fit
            first = first_line(error)
            raise ConfigError(
                f"network.name = {cfg.network.name!r}: cannot take {observations_of(cfg, self.env)}: {first}"
            ) from None
        if saved is not None:  # NaN weights would train from NaN
            check_finite_weights(saved, cfg.resume, [name for name, _ in self.loss.named_parameters()])
        self.max_grad_norm = cfg.optim.max_grad_norm or math.inf
        self.total_frames = cfg.total_frames  # read once: an OmegaConf lookup costs tens of us
        self.anneal_lr = cfg.optim.anneal_lr  # read once: an OmegaConf lookup per update costs ~50 us
        self.anneal_frames = cfg.optim.get("anneal_frames") or cfg.total_frames
        # frames between CSV rows and progress-bar refreshes (0: every batch); see log_due. Rows
        # are means since the last one: TorchRL's CSV logger checks and flushes its file for
        # every scalar, ~0.1 ms per batch of A2C's 40 frames on CartPole when written every batch
        self.log_interval_frames = cfg.logger.interval_frames
        self._since_log: list = []  # (losses, grad norm or None) of the gradient steps since the last row
        self._episodes_since_log: list[float] = []  # episode totals and lengths since the last row
        self._lengths_since_log: list[float] = []
        self._eval_env = None

        self.frames = 0  # env frames collected over the whole run, resumes included
        self.updates = 0
        self.running_reward: float | None = None
        self.last_eval: float | None = None
        self.last_eval_frames: int | None = None
        self.solved_at: int | None = None
        self.wall_time = 0.0  # seconds of training over the whole run, resumes included (logged)
        self.saved_frames: int | None = None  # frames of the last checkpoint written or resumed
        if saved is not None:
            self._restore(saved)
            self.saved_frames = self.frames
            # the rows logged after the checkpoint (up to a kill) are logged again by this run
            make_latest(find_checkpoint(cfg.resume), self.run_dir)
            cut_logs(self.run_dir, self.frames)
        self.initial_norm = self.parameter_norm()  # of this invocation's start: divergence is growth from it
        self._stop_signal: int | None = None  # SIGINT / SIGTERM received: stop after this batch
        self._last_losses: TensorDictBase | None = None  # the losses of the last gradient step (named by a non-finite stop)
        self.next_eval = next_multiple(self.frames, cfg.eval.interval_frames)
        self.next_checkpoint = next_multiple(self.frames, cfg.checkpoint.interval_frames)

        # seeded before the collector takes its first reset (a resume continues on a new stream)
        self.env.set_seed(cfg.seed + self.frames)
        self.collector = self._make_collector()

    def _act_once(self) -> None:
        """The actor's deterministic action for a zero observation of the env's spec (a
        network that cannot take the env's observations fails here, before any training);
        the RNG streams are left as they were."""
        with torch.random.fork_rng(devices=[]), torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            self.actor(self.env.observation_spec.zero().to(self.device))

    # ------------------------------------------------------------- subclass hooks
    def _make_env(self):
        """The training env (default: :func:`~pg_modules.app.builders.envs.make_env` on the CPU)."""
        return make_env(self.cfg.env, seed=self.cfg.seed)

    def _build(self) -> None:  # pragma: no cover - every subclass defines it
        """Sets ``actor``, ``loss``, ``optimizer`` and ``parameters`` (and whatever the update needs)."""
        raise NotImplementedError

    def _make_collector(self):  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def _update(self, batch: TensorDictBase, frames_before_batch: int) -> dict | None:  # pragma: no cover
        """Trains on one collected batch, recording its gradient steps in ``_since_log`` and its
        episodes (:meth:`_track_episodes`); returns the row to log (:meth:`_row`) when
        :meth:`log_due`, else ``None``."""
        raise NotImplementedError

    def log_due(self) -> bool:
        """Whether the current batch gets a CSV row: every batch when
        :attr:`log_interval_frames` is 0, else once that many frames have passed since the
        last row (and at the budget's end)."""
        return not self.log_interval_frames or self.frames >= self.next_log or self.frames >= self.total_frames

    def _extra_state(self) -> dict:
        """Subclass entries of the checkpoint."""
        return {}

    def _restore_extra(self, state: dict) -> None:
        """Subclass part of a resume (after the shared one)."""

    def _configured_lrs(self) -> list[float]:
        """The configured learning rate of each optimizer parameter group (a resume resets them)."""
        return [self.cfg.optim.lr] * len(self.optimizer.param_groups)

    def _log_extra(self) -> dict:
        """Metrics the subclass adds to each logged row."""
        return {}

    # ------------------------------------------------------------------ loop
    def train(self) -> dict:
        """Run until ``total_frames`` (or the env's ``solved_reward`` when ``eval.stop_when_solved``)."""
        cfg = self.cfg
        # which hardware the run's figures come from (a refused resume never gets here: its logs stay as they were)
        logging.getLogger("pg_modules").info("%s; %s; %s", machine_line(self.device), self.threads_note, self.precision_note)
        total_frames, stop_when_solved = cfg.total_frames, cfg.eval.stop_when_solved
        logger = RunLogger.from_config(cfg, self.run_dir, self.frames)  # CSV, + TensorBoard / wandb (logger.name)
        frames_before = self.frames
        collector_frames = 0
        start = time.perf_counter()
        wall_time_before = self.wall_time
        fps = 0.0  # frames/s up to the last update (the final evaluation and save excluded)
        log_interval = self.log_interval_frames
        self.next_log = self.frames  # the first batch is logged
        self._stop_signal = None
        # collector.mode=episodes: a batch of whole episodes ends at the budget, mid-batch (its
        # unfinished rest is dropped); collector.mode=steps: the last batch is the last that ends within it
        self._frames_left = total_frames - self.frames
        self._stop_at_budget = cfg.collector.mode == "episodes"
        # the frames one more batch takes at least: a whole rollout, or one frame (episodes)
        next_batch = 1 if self._stop_at_budget else steps_batch_frames(cfg)
        if self._start_over:  # the logs of a run that never saved a checkpoint (checks passed: it starts)
            cut_logs(self.run_dir, -1)
        handlers = self._install_stop_handlers()
        try:
            # a resumed run that already reached its budget only re-evaluates and saves
            more = self.frames + next_batch <= total_frames
            for batch in _until_error_after_stop(self.collector if more else (), self):
                frames_before_batch = self.frames
                # the collector's own count includes steps of episodes still in flight
                collector_frames_now = frames_collected(self.collector)
                self.frames += collector_frames_now - collector_frames
                collector_frames = collector_frames_now
                updates_before = self.updates
                metrics = self._update(batch, frames_before_batch)
                self._check_parameters(frames_before_batch, updates_before)
                elapsed = time.perf_counter() - start
                fps = (self.frames - frames_before) / elapsed
                self.wall_time = wall_time_before + elapsed
                if metrics is not None:  # when log_due()
                    self._log_row(logger, metrics, fps)
                    self.next_log = self.frames + log_interval
                if self.frames >= self.next_eval:
                    self._evaluate(logger)
                if self.frames >= self.next_checkpoint:
                    self.save()
                    self.next_checkpoint = next_multiple(self.frames, cfg.checkpoint.interval_frames)
                # a resumed run that was solved before goes on: only a new solve stops it
                solved_now = self.solved_at is not None and self.solved_at > frames_before
                # collector.mode=steps: no batch that would end past the budget (CleanRL's total // batch batches)
                if self.frames + next_batch > total_frames or (stop_when_solved and solved_now) or self._stop_signal is not None:
                    break
            if self._since_log or self._episodes_since_log:  # a stop between rows (solved, a signal): the last one
                self._log_row(logger, self._row(), fps)
            if self._stop_signal is not None:  # SIGINT / SIGTERM: a checkpoint of this batch, no final evaluation
                self.save()
                raise TrainingInterrupted(self._stop_signal, self.frames, self.run_dir)
            if self.last_eval_frames != self.frames:  # always report the final policy
                self._evaluate(logger)
            self.save()
        finally:
            self._restore_stop_handlers(handlers)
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

    def _collection_should_stop(self) -> bool:
        """:class:`~pg_modules.app.trainers.collectors.StoppablePolicy`'s question before each env
        step: stop at a signal, or (whole-episode batches) once the
        collector's chunks (``collector.frames_per_batch`` steps each, in which TorchRL assembles
        the episodes) have reached the budget."""
        if self._stop_signal is not None:
            return True
        if not self._stop_at_budget:
            return False
        collector = getattr(self, "collector", None)  # (None while the collector is built)
        return collector is not None and frames_collected(collector) >= self._frames_left

    # ---------------------------------------------------------------- signals
    def _install_stop_handlers(self) -> dict:
        """SIGINT and SIGTERM set :attr:`_stop_signal`: the loop ends the batch, saves a
        checkpoint and raises :class:`TrainingInterrupted`. A second signal stops at once
        (``KeyboardInterrupt``; the last checkpoint stays). Only in the main thread (elsewhere
        Python cannot install handlers): the previous handlers, to restore."""
        if threading.current_thread() is not threading.main_thread():
            return {}

        def handler(signum, frame):
            if self._stop_signal is not None:
                raise KeyboardInterrupt(signum)  # the signal's number: train.py exits 128 + it
            self._stop_signal = signum

        previous = {}
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, handler)
        return previous

    @staticmethod
    def _restore_stop_handlers(previous: dict) -> None:
        for signum, handler in previous.items():
            signal.signal(signum, handler)

    def _log_row(self, logger: RunLogger, metrics: dict, fps: float) -> None:
        """Writes a CSV row (``metrics`` plus frames/s, wall time and :meth:`_log_extra`) and
        refreshes the progress bar."""
        metrics["train/fps"] = fps
        metrics["train/wall_time"] = self.wall_time
        metrics.update(self._log_extra())
        logger.log(metrics, self.frames)
        logger.progress(
            self.frames,
            reward=metrics.get("train/episode_reward"),
            running=self.running_reward,
            eval=self.last_eval,
            fps=fps,
        )

    # --------------------------------------------------------------- updates
    def _gradient_step(
        self, batch: TensorDictBase, grad_norm: bool = True, losses: TensorDictBase | None = None
    ) -> tuple[TensorDictBase, torch.Tensor | None]:
        """One optimizer step on the loss of ``batch`` (or on ``losses``, the loss terms the
        caller computed from it): ``(detached losses, grad norm)``; :class:`TrainingDiverged`
        (nothing stepped) on a NaN or infinite loss. Parameters the loss does not reach keep no
        gradient and are not stepped. Without ``grad_norm`` and without ``optim.max_grad_norm``
        the norm is not computed (``None``)."""
        if losses is None:
            losses = self.loss(batch)
        loss = total_loss(losses)
        if not torch.isfinite(loss):
            raise TrainingDiverged(
                f"non-finite loss at frame {self.frames}, update {self.updates + 1} ({self._loss_terms(losses)}); "
                f"nothing was stepped and {self._kept()}"
            )
        if self.flat_parameters is not None:  # gradients are views into its .grad: zeroed in place
            flat_grad = self.flat_parameters.grad
            assert flat_grad is not None  # flatten_parameters gives it one, never set to None
            flat_grad.zero_()
        else:
            self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        norm = None
        losses = losses.detach()
        self._last_losses = losses
        if grad_norm or self.max_grad_norm != math.inf:
            norm = clip_grad_norm(self.parameters, self.max_grad_norm)
            if not torch.isfinite(norm):  # a finite loss, a NaN or infinite gradient: nothing stepped
                raise TrainingDiverged(
                    f"non-finite gradient at frame {self.frames}, update {self.updates + 1} "
                    f"({self._loss_terms(losses)}): {self._non_finite_key(grads=True)}; "
                    f"nothing was stepped and {self._kept()}"
                )
        self.optimizer.step()
        return losses, norm

    def _loss_terms(self, losses) -> str:
        if losses is None:
            return "no loss computed"
        return (
            ", ".join(
                f"{key}={float(value.detach().float().mean()):.4g}" for key, value in losses.items() if key.startswith("loss")
            )
            or "no loss terms"
        )

    def _kept(self) -> str:
        where = "no checkpoint yet" if self.saved_frames is None else f"frame {self.saved_frames}"
        return f"the last checkpoint in {self.run_dir} ({where}) is kept"

    def _non_finite_key(self, grads: bool = False) -> str:
        """The first parameter (its name in the loss module) with a NaN or infinite value (or gradient)."""
        for name, p in self.loss.named_parameters():
            tensor = p.grad if grads else p
            if tensor is not None and not bool(torch.isfinite(tensor).all()):
                nan = bool(torch.isnan(tensor).any())
                return f"{'gradient of ' if grads else ''}{name} is {'NaN' if nan else 'infinite'}"
        return "(no single parameter found)"

    def parameters_finite(self) -> bool:
        """Whether every trained parameter is finite: a sum over :attr:`flat_parameters` where
        there is one, else one per parameter (a NaN or infinity makes it non-finite; a sum that
        overflows on finite values is told apart by the exact per-parameter pass). ~6 us on
        CartPole A2C's flat parameter, ~35 us over DDPG HalfCheetah's 12 tensors (``isfinite``
        would take ~16 and ~400 us)."""
        params = [self.flat_parameters] if self.flat_parameters is not None else self.parameters
        total = params[0].detach().sum() if len(params) == 1 else torch.stack([p.detach().sum() for p in params]).sum()
        if bool(torch.isfinite(total)):
            return True
        return all(bool(torch.isfinite(p).all()) for p in params)

    def _check_parameters(self, frames_before_batch: int, updates_before: int) -> None:
        """:class:`TrainingDiverged` when the updates of the last batch left a parameter NaN or
        infinite (after finite losses and gradients: an optimizer step that overflowed); the
        checkpoint on disk is not touched."""
        if self.updates == updates_before:
            return
        steps = f"update {self.updates}" if self.updates == updates_before + 1 else f"updates {updates_before + 1}-{self.updates}"
        norm = self.parameter_norm()  # finite unless a parameter is (or squares overflow: the exact check tells)
        if not math.isfinite(norm) and not self.parameters_finite():
            raise TrainingDiverged(
                f"non-finite parameter after {steps} at frame {self.frames} (last losses: {self._loss_terms(self._last_losses)}): "
                f"{self._non_finite_key()}; nothing was saved and {self._kept()}"
            )
        if not norm <= DIVERGENCE_GROWTH * max(self.initial_norm, 1.0):  # (an overflowed norm is divergence too)
            raise TrainingDiverged(
                f"diverging parameters after {steps} at frame {self.frames} (last losses: {self._loss_terms(self._last_losses)}): "
                f"their norm grew from {self.initial_norm:.3g} to {norm:.3g}, over {DIVERGENCE_GROWTH:g}x "
                f"(optim.lr = {self.cfg.optim.lr:g} too large?); nothing was saved and {self._kept()}"
            )

    def parameter_norm(self) -> float:
        """Returns the 2-norm of all trained parameters together (:attr:`initial_norm` at the
        start; the divergence check after each batch)."""
        params = [self.flat_parameters] if self.flat_parameters is not None else self.parameters
        return float(torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(p.detach()) for p in params])))

    def _anneal_learning_rate(self, frames_before_batch: int) -> None:
        """``optim.anneal_lr``: each group's learning rate falls linearly towards 0 at
        ``optim.anneal_frames`` (``total_frames`` when null; CleanRL's rule: the first batch is
        trained with the full rate)."""
        if self.anneal_lr:
            remaining = max(0.0, 1.0 - frames_before_batch / self.anneal_frames)
            for group, lr in zip(self.optimizer.param_groups, self._configured_lrs(), strict=True):
                group["lr"] = lr * remaining

    def _track_episodes(self, batch: TensorDictBase, raw_reward: torch.Tensor) -> None:
        """Running reward every batch; the episode totals and lengths kept for the next row."""
        metrics = self._episode_metrics(batch, raw_reward, {})  # returns at once when no episode ended
        episodes = metrics.get("train/episodes")
        if episodes:
            self._episodes_since_log.extend([metrics["train/episode_reward"]] * episodes)
            self._lengths_since_log.extend([metrics["train/episode_length"]] * episodes)

    def _row(self) -> dict:
        """A CSV row: the means over the gradient steps (each loss; the gradient norm where one was
        computed) and over the episodes since the last row, and the running reward."""
        metrics = {}
        if self._since_log:
            losses = torch.stack([step[0] for step in self._since_log]).mean(dim=0)
            # torch.stack of tensordicts is a tensordict (TensorDict's __torch_function__); torch types it Tensor
            metrics = {f"train/{key}": float(value) for key, value in losses.items() if value.ndim == 0}  # type: ignore[attr-defined]
            norms = [step[1] for step in self._since_log if step[1] is not None]
            if norms:
                metrics["train/grad_norm"] = float(torch.stack(norms).mean())
        if self._episodes_since_log:
            metrics["train/episode_reward"] = sum(self._episodes_since_log) / len(self._episodes_since_log)
            metrics["train/episode_length"] = sum(self._lengths_since_log) / len(self._lengths_since_log)
            metrics["train/episodes"] = len(self._episodes_since_log)
            assert self.running_reward is not None  # set with the episodes (_episode_metrics)
            metrics["train/running_reward"] = self.running_reward
        self._since_log, self._episodes_since_log, self._lengths_since_log = [], [], []
        return metrics

    def _episode_metrics(self, batch: TensorDictBase, raw_reward: torch.Tensor, metrics: dict) -> dict:
        """Adds the episodes that ended in ``batch`` to ``metrics`` and the running reward:
        raw totals at the episodes' ends (done, or ``game_over`` where an Atari env ends
        training episodes at each lost life; ``compact_obs`` keeps only the root entries)."""
        done = batch.get(("next", "game_over"), None)
        done = (batch.get(("next", "done")) if done is None else done).reshape(-1).cpu().numpy()
        if not done.any():
            return metrics
        # numpy on these few entries: a fifth of the cost of the same torch ops (~-0.1 ms per
        # A2C update on CartPole)
        totals = batch.get(("next", "episode_reward"), None)
        if totals is None:
            totals = batch.get("episode_reward") + raw_reward
        episode_rewards = totals.reshape(-1).cpu().numpy()[done]
        for reward in episode_rewards.tolist():
            self.running_reward = (
                reward
                if self.running_reward is None
                else RUNNING_REWARD_DECAY * self.running_reward + (1 - RUNNING_REWARD_DECAY) * reward
            )
        metrics["train/episode_reward"] = float(episode_rewards.mean())
        metrics["train/episode_length"] = float(batch.get("step_count").reshape(-1).cpu().numpy()[done].mean() + 1)
        metrics["train/running_reward"] = self.running_reward
        metrics["train/episodes"] = len(episode_rewards)
        return metrics

    # ------------------------------------------------------------ evaluation
    def _evaluate(self, logger: RunLogger) -> None:
        """Deterministic evaluation of :attr:`actor` on ``eval.episodes`` parallel envs; with
        ``eval.video``, ``eval.video_episodes`` more on one rendering env, written to
        ``<run_dir>/videos/eval_<frames>.mp4`` (:mod:`pg_modules.app.video`)."""
        cfg = self.cfg
        if self._eval_env is None:
            self._eval_env = make_eval_env(cfg.env, self.env, seed=cfg.seed + 1_000_003, num_envs=cfg.eval.episodes)
        self.actor.eval()
        rewards = evaluate(self._eval_env, self.actor, cfg.eval.max_steps)
        self.actor.train()
        self.last_eval, spread = float(rewards.mean()), float(rewards.std(correction=0))
        self.last_eval_frames = self.frames
        logger.log({"eval/reward_mean": self.last_eval, "eval/reward_std": spread, "eval/wall_time": self.wall_time}, self.frames)
        logger.write(f"[eval] frames {self.frames}: reward {self.last_eval:.2f} +- {spread:.2f}")
        if cfg.eval.get("video", False):  # eval.video_episodes more episodes on one rendering env
            from pg_modules.app.video import VIDEO_DIR, make_video_env, record_video

            video_env = make_video_env(
                cfg.env, self.env, seed=cfg.seed + 2_000_003
            )  # built, used, closed: no env held between evaluations
            try:
                self.actor.eval()
                video = record_video(
                    video_env,
                    self.actor,
                    self.run_dir / VIDEO_DIR / f"eval_{self.frames}.mp4",
                    max_steps=cfg.eval.max_steps,
                    episodes=cfg.eval.get("video_episodes", 1),
                )
            finally:
                self.actor.train()
                video_env.close()
            logger.log_video(video["path"], self.frames)
            logger.write(f"[eval] video {video['path']}: {video['frames']} frames, return {video['returns']}")
        solved = cfg.env.get("solved_reward")
        if solved is not None and self.last_eval >= solved and self.solved_at is None:
            self.solved_at = self.frames
            logger.write(f"[eval] solved (>= {solved}) at {self.frames} frames")
        self.next_eval = next_multiple(self.frames, cfg.eval.interval_frames)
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
            **self._extra_state(),
        }

    def save(self) -> Path:
        """Atomically write ``<run_dir>/checkpoint.pt`` (``checkpoint.keep`` kept); never a
        checkpoint whose parameters are not finite (:class:`TrainingDiverged`)."""
        norm = self.parameter_norm()  # finite unless a parameter is (or squares overflow: the exact check tells)
        if not math.isfinite(norm) and not self.parameters_finite():
            raise TrainingDiverged(
                f"non-finite parameter at frame {self.frames}: {self._non_finite_key()}; nothing was saved and {self._kept()}"
            )
        path = save_checkpoint(self.state_dict(), self.run_dir, keep=self.cfg.checkpoint.get("keep", 1))
        self.saved_frames = self.frames
        return path

    def _saved_optimizer_state(self, saved: dict) -> dict:
        """The checkpoint's optimizer state, laid out for :attr:`flat_parameters` where it was
        saved over the separate parameters (a checkpoint from before they were flattened)."""
        if self.flat_parameters is None:
            return saved
        sizes = [p.numel() for p in self.loss.parameters() if p.requires_grad]
        return flat_optimizer_state(saved, sizes) or saved  # None: not per-parameter (already flat)

    def _restore(self, state: dict) -> None:
        saved = state["config"]
        for group in self.RESUME_GROUPS:
            if saved[group]["name"] != self.cfg[group]["name"]:
                raise ResumeError(
                    f"resume = {self.cfg.resume}: the checkpoint was trained with {group}={saved[group]['name']}, "
                    f"this run asks for {group}={self.cfg[group]['name']}"
                )
        # the run's config is authoritative for hyperparameters the loss and optimizer also
        # keep in their state (resume=... algo.entropy_coeff=0.01 optim.lr=1e-4 means what it says)
        own = self.loss.state_dict()
        configured = {key: value.clone() for key, value in own.items() if key.rsplit(".", 1)[-1] in CONFIG_BUFFERS}
        # a config buffer the loss no longer keeps in its state (ReinforceLoss's coefficients, saved
        # before they became non-persistent) is the config's anyway: an older checkpoint still loads
        saved_loss = {
            key: value for key, value in state["loss"].items() if key in own or key.rsplit(".", 1)[-1] not in CONFIG_BUFFERS
        }
        try:
            self.loss.load_state_dict(saved_loss)
            self.optimizer.load_state_dict(self._saved_optimizer_state(state["optimizer"]))
        except (RuntimeError, ValueError, KeyError) as error:
            first_line = str(error).strip().splitlines()[0]
            raise ResumeError(
                f"resume = {self.cfg.resume}: the checkpoint does not fit this run's model or optimizer "
                f"(changed network, head, baseline or optimizer?): {first_line}"
            ) from error
        self.loss.load_state_dict(configured, strict=False)
        for param_group, lr in zip(self.optimizer.param_groups, self._configured_lrs(), strict=True):
            param_group["lr"] = lr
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
        self._restore_extra(state)
        set_rng_state(state["rng"])


def _until_error_after_stop(batches, trainer: Trainer):
    """``batches``, each collected with the trainer's :attr:`~Trainer.collection_threads`, ended
    without an error when the collector fails after a stop signal (a Ctrl-C in a terminal also
    reaches the collector's worker processes): the trainer's state is that of the last finished
    batch, which the interrupted run then saves."""
    iterator = iter(batches)
    while True:
        try:
            batch = _collect(iterator, trainer)
        except StopIteration:
            return
        except CollectionStopped:  # the budget or a signal, mid-batch: the batch is dropped
            return
        except Exception:
            if trainer._stop_signal is None:
                raise
            return
        yield batch


def _collect(iterator, trainer: Trainer):
    """``next(iterator)`` with torch at the trainer's collection threads (``collector.threads``),
    back at the update's (``threads``) after it."""
    if trainer.collection_threads == trainer.update_threads:
        return next(iterator)
    torch.set_num_threads(trainer.collection_threads)
    try:
        return next(iterator)
    finally:
        torch.set_num_threads(trainer.update_threads)


def steps_batch_frames(cfg) -> int:
    """Frames of one ``collector.mode=steps`` batch: ``env.num_envs x collector.steps_per_env``
    (times the workers for ``multi_sync``).

    Example:
        >>> from hydra import compose, initialize_config_dir
        >>> from pg_modules.app.config import CONF_DIR
        >>> with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        ...     cfg = compose("config", overrides=["algo=ppo", "env=pong"])
        >>> steps_batch_frames(cfg)
        1024
    """
    return frames_per_batch(cfg.collector, cfg.env.num_envs * cfg.collector.steps_per_env)


def resolve_device_and_threads(cfg) -> torch.device:
    """``cfg.device`` resolved, and an explicit ``cfg.threads`` (N >= 1) set; ``auto`` is resolved once
    the env is built (:func:`~pg_modules.app.builders.threads.threads_choice`), 0 keeps torch's default."""
    set_threads(cfg.threads)
    return resolve_device(cfg.device)


def run_precision(cfg, env, device: torch.device, saved: dict | None) -> tuple[torch.dtype, str]:
    """The networks' dtype and how it was chosen: the checkpoint's when resuming under
    ``precision=auto`` (not measured again), else :func:`precision_choice`'s; an explicit
    ``precision`` must match the checkpoint's (else :class:`ResumeError`)."""
    trained = None if saved is None else saved.get("precision")
    if trained is not None and cfg.precision == "auto":
        return getattr(torch, trained), f"precision=auto: {trained}, the checkpoint's"
    choice = precision_choice(cfg, env, device)
    if trained is None or str(choice.dtype).removeprefix("torch.") == trained:
        return choice.dtype, choice.note
    raise ResumeError(
        f"resume = {cfg.resume}: the checkpoint's networks computed in {trained}, this run asks for "
        f"precision={cfg.precision}: resume with precision={trained} or precision=auto"
    )


def next_multiple(frames: int, interval: int) -> float:
    """The first multiple of ``interval`` above ``frames`` (never, for interval 0)."""
    if not interval:
        return math.inf
    return (frames // interval + 1) * interval

"""``algo=ddpg``: deterministic policy gradient from a replay buffer, with target networks and Polyak
averaging, :class:`~pg_modules.objectives.DPGLoss` in the off-policy trainer.

It pairs with a continuous action space, ``network=mlp`` without a shared trunk, step batches, and a
replay buffer larger than its warm-up.

Example:
    >>> from hydra import compose, initialize_config_dir
    >>> from pg_modules.app.config import CONF_DIR, ConfigError
    >>> with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
    ...     cfg = compose("config", overrides=["algo=ddpg", "env=cartpole"])
    >>> try:
    ...     DDPG.schema.check(cfg)
    ... except ConfigError as error:
    ...     print(error)
    algo.name = 'ddpg': DPG needs a continuous action space; env=cartpole has discrete actions
"""

from __future__ import annotations

import torch

from pg_modules.app.algorithms.base import BATCH_MODE, GAMMA, LOSS_TYPES, Algorithm
from pg_modules.app.builders.modules import build_critic, build_deterministic_actor
from pg_modules.app.config.fields import Bool, Choice, Int, Real, Str, fail
from pg_modules.app.run_folder import folder_problem
from pg_modules.modules import NOISES
from pg_modules.objectives.dpg import DPGLoss

__all__ = ["DDPG", "BUFFER_STORAGES", "BUFFER_ON_RESUME"]

#: ``algo.buffer_storage``: TorchRL's storage in memory or memory-mapped on disk
BUFFER_STORAGES = ("memory", "disk")
#: ``algo.buffer_on_resume``: a saved replay buffer that fails its checks refuses the resume
#: (``verify``), or the run goes on with an empty buffer (``refill``); a sound one loads either way
BUFFER_ON_RESUME = ("verify", "refill")


def deterministic_model(cfg, env, critic_kind: str, precision: torch.dtype | None = None):
    """``(mu(s), Q(s, a))``: a deterministic actor bounded to the env's action spec, and its critic."""
    observation_spec, action_spec = env.observation_spec, env.full_action_spec
    actor = build_deterministic_actor(cfg.network, observation_spec, action_spec, precision=precision)
    critic = build_critic(cfg.network, observation_spec, kind=critic_kind, action_spec=action_spec, precision=precision)
    return actor, critic


def dpg_loss(cfg, actor, critic) -> DPGLoss:
    """The :class:`~pg_modules.objectives.DPGLoss` of an ``algo=ddpg`` config, with its TD(0) target
    r + gamma (1 - terminated) Q'(s', mu'(s'))."""
    loss = DPGLoss(actor, critic, loss_function=cfg.loss_function, delay_actor=cfg.delay_actor, delay_value=cfg.delay_value)
    return loss.make_value_estimator(gamma=cfg.gamma)


def _pairings(cfg) -> None:
    """algo=ddpg: continuous actions and two vector-input networks."""
    if cfg.env.action_space != "continuous":
        fail("algo.name", cfg.algo.name, f"DPG needs a continuous action space; env={cfg.env.name} has discrete actions")
    if cfg.network.name != "mlp":
        fail("network.name", cfg.network.name, "algo=ddpg's Q(s, a) concatenates observation and action: use network=mlp")
    if cfg.network.shared_trunk is not False:
        fail("network.shared_trunk", cfg.network.shared_trunk, "algo=ddpg trains separate actor and critic networks: use false")


def _buffer_dir(cfg) -> None:
    """algo.buffer_dir: a folder the disk buffer can write (only algo.buffer_storage=disk reads it)."""
    folder = cfg.algo.buffer_dir
    if folder is None:
        return
    if cfg.algo.buffer_storage != "disk":
        fail("algo.buffer_dir", folder, "is the disk buffer's folder: use it with algo.buffer_storage=disk, or null")
    problem = folder_problem(folder)
    if problem is not None:
        fail("algo.buffer_dir", folder, problem)


def _buffer_and_noise(cfg) -> None:
    algo = cfg.algo
    if algo.learning_starts >= algo.buffer_size:
        fail("algo.learning_starts", algo.learning_starts, f"must be below algo.buffer_size = {algo.buffer_size}")
    if algo.noise == "ou" and algo.noise_sigma_end is not None and algo.noise_sigma_end > algo.noise_sigma:
        fail(
            "algo.noise_sigma_end",
            algo.noise_sigma_end,
            f"noise=ou anneals down: must be at most algo.noise_sigma = {algo.noise_sigma}",
        )


DDPG = Algorithm(
    "ddpg",
    fields=(
        GAMMA,
        Real("tau", 0.0, 1.0, low_open=True),
        Choice("loss_function", LOSS_TYPES),
        Bool("delay_actor"),
        Bool("delay_value"),
        Real("actor_lr", 0.0, low_open=True, optional=True),
        Int("batch_size", 1),
        Int("buffer_size", 1),
        Choice("buffer_storage", BUFFER_STORAGES),
        Str("buffer_dir", optional=True, allowed="must be a folder path or null"),
        Bool("save_buffer"),
        Choice("buffer_on_resume", BUFFER_ON_RESUME),
        Int("init_random_frames", 0),
        Int("learning_starts", 0),
        Real("updates_per_frame", 0.0, low_open=True),
        Int("policy_frequency", 1, optional=True, if_present=True),
        Choice("noise", NOISES),
        Real("noise_sigma", 0.0),
        Real("noise_sigma_end", 0.0, optional=True),
        Int("noise_annealing_frames", 0),
        Real("ou_theta", 0.0, low_open=True),
        Real("ou_dt", 0.0, low_open=True),
    ),
    loss=dpg_loss,
    rules=(_pairings, BATCH_MODE, _buffer_and_noise, _buffer_dir),
    critic="state_action_value",
    model=deterministic_model,
    off_policy=True,
    batch_mode="steps",
    batch_mode_reason="collects env.num_envs x steps_per_env frames per batch: use steps",
)

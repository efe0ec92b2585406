"""Validation of a composed run config, before anything expensive is built.

Hydra already rejects unknown group options (``env=foo`` lists the choices) and
unknown keys (the config is in struct mode). :func:`validate` checks the values:
ranges, types, choices and impossible combinations, and raises :class:`ConfigError`
with one line naming the field and what is allowed.

Example:
    >>> from omegaconf import OmegaConf
    >>> try:
    ...     check_range(OmegaConf.create({"algo": {"gamma": 1.5}}), "algo.gamma", 0.0, 1.0)
    ... except ConfigError as error:
    ...     print(error)
    algo.gamma = 1.5: must be a number in [0.0, 1.0]
"""

from __future__ import annotations

import math
import re
from numbers import Real

import torch
from omegaconf import DictConfig, ListConfig, OmegaConf

from pg_modules.advantages import BASELINES
from pg_modules.envs.factory import BACKENDS, GYM_BACKENDS
from pg_modules.envs.gym_vector import VECTORIZATIONS
from pg_modules.modules import CONTINUOUS_HEADS, DISCRETE_HEADS, HEADS, NETWORKS, NOISES, PRECISIONS, SIGMA_MODES
from pg_modules.modules.networks import ACTIVATIONS
from pg_modules.objectives.factory import ALGOS, CRITIC_TARGETS, ESTIMATORS, OFF_POLICY_ALGOS, RETURN_TYPES
from pg_modules.trainers.common import LOGGER_BACKENDS, OPTIMIZERS, WANDB_MODES, find_checkpoint, logger_requirement
from pg_modules.trainers.collectors import COLLECTOR_KINDS
from pg_modules.trainers.off_policy import BUFFER_STORAGES
from pg_modules.utils import missing_package

__all__ = ["ConfigError", "validate", "check_range", "check_int", "check_choice", "check_logger", "check_video"]

ACTION_SPACES = ("discrete", "continuous")
#: networks that read frames, and the pixel env backends each one is for
IMAGE_NETWORKS = {
    "karpathy": ("pong",),
    "atari_cnn": ("pong",),
    "nature_cnn": ("atari", "pong"),  # 4x84x84 stacks (or Pong's 80x80 frames)
}
LOSS_TYPES = ("l2", "l1", "smooth_l1")
#: ``collector.mode``: whole episodes per batch, or ``steps_per_env`` steps of every env
COLLECTOR_MODES = ("episodes", "steps")
#: ALE Pong's minimal action set: NOOP, FIRE, RIGHT (up), LEFT (down), RIGHTFIRE, LEFTFIRE
PONG_ACTIONS = 6


class ConfigError(ValueError):
    """A config value that is out of range, of the wrong type, or impossible with another."""


def _get(cfg, field):
    return OmegaConf.select(cfg, field, throw_on_missing=True)


def _fail(field, value, allowed):
    raise ConfigError(f"{field} = {value!r}: {allowed}")


def check_range(cfg, field, low=-math.inf, high=math.inf, *, low_open=False, high_open=False, optional=False):
    """``field`` is a real number within [low, high] (ends open when asked)."""
    value = _get(cfg, field)
    if value is None and optional:
        return
    if high == math.inf:  # no upper bound: infinity is never a usable value
        allowed = "must be a finite number" + ("" if low == -math.inf else f" {'>' if low_open else '>='} {low}")
    else:
        lo, hi = ("(" if low_open else "["), (")" if high_open else "]")
        allowed = f"must be a number in {lo}{low}, {high}{hi}"
    allowed += " or null" if optional else ""
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        _fail(field, value, allowed)
    if value < low or value > high or (low_open and value == low) or (high_open and value == high):
        _fail(field, value, allowed)


def check_int(cfg, field, minimum=0):
    """``field`` is an integer >= ``minimum``."""
    value = _get(cfg, field)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        _fail(field, value, f"must be an integer >= {minimum}")


def check_choice(cfg, field, choices):
    value = _get(cfg, field)
    if value not in choices:
        _fail(field, value, f"must be one of {', '.join(map(str, choices))}")


def check_bool(cfg, field):
    value = _get(cfg, field)
    if not isinstance(value, bool):
        _fail(field, value, "must be true or false")


def validate(cfg: DictConfig) -> None:
    """Raise :class:`ConfigError` on the first invalid field of a run config."""
    check_int(cfg, "seed", 0)
    device = _get(cfg, "device")
    if not isinstance(device, str) or not re.fullmatch(r"auto|cpu|cuda(:\d+)?|mps", device):
        _fail("device", device, "must be auto, cpu, cuda, cuda:<index> or mps")
    if device.startswith("cuda") and not torch.cuda.is_available():
        _fail("device", device, "CUDA is not available on this machine: use auto or cpu")
    if device.startswith("cuda:") and int(device[5:]) >= torch.cuda.device_count():
        _fail("device", device, f"this machine has {torch.cuda.device_count()} CUDA device(s)")
    if device == "mps" and not torch.backends.mps.is_available():
        _fail("device", device, "MPS is not available on this machine: use auto or cpu")
    check_int(cfg, "threads", 0)
    check_choice(cfg, "precision", PRECISIONS)
    check_int(cfg, "total_frames", 1)
    check_choice(cfg, "collector.mode", COLLECTOR_MODES)
    check_int(cfg, "collector.episodes_per_batch", 1)
    check_int(cfg, "collector.frames_per_batch", 1)
    check_int(cfg, "collector.steps_per_env", 1)
    _validate_collector(cfg)
    check_int(cfg, "eval.interval_frames", 0)
    check_int(cfg, "eval.episodes", 1)
    check_int(cfg, "eval.max_steps", 1)
    check_bool(cfg, "eval.stop_when_solved")
    check_int(cfg, "checkpoint.interval_frames", 0)
    check_video(cfg)
    check_logger(cfg)

    _validate_env(cfg)  # first: the algo's checks use env.num_envs
    _validate_algo(cfg)
    _validate_model(cfg)
    _validate_optim(cfg)

    if cfg.resume is not None:
        try:
            find_checkpoint(cfg.resume)
        except FileNotFoundError as error:
            _fail("resume", cfg.resume, str(error).removeprefix("resume: "))


def check_video(cfg):
    """``eval.video`` is a bool, ``eval.video_episodes`` an integer >= 1, and with videos on,
    imageio's ffmpeg plugin imports (a one-line ``pip install`` hint otherwise) and a gym env
    renders a frame (``pygame`` for classic control, an OpenGL backend for MuJoCo).

    Example:
        >>> from omegaconf import OmegaConf
        >>> try:
        ...     check_video(OmegaConf.create({"eval": {"video": "yes", "video_episodes": 1}}))
        ... except ConfigError as error:
        ...     print(error)
        eval.video = 'yes': must be true or false
    """
    check_bool(cfg, "eval.video")
    check_int(cfg, "eval.video_episodes", 1)
    if cfg.eval.video:
        from pg_modules.envs.video import make_video_env, video_requirement

        hint = video_requirement()
        if hint is not None:
            _fail("eval.video", True, hint)
        if OmegaConf.select(cfg, "env.backend") in GYM_BACKENDS:  # a rendered frame, before any training
            try:
                make_video_env(cfg.env, seed=0).close()
            except RuntimeError as error:
                _fail("eval.video", True, str(error))


def check_logger(cfg):
    """The ``logger`` fields, and that the chosen backend's package imports (a one-line
    ``pip install`` hint otherwise). Configs without ``logger.name`` (before the logger group)
    log to CSV.

    Example:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"logger": {"name": "tb", "progress_bar": True, "interval_frames": 0}})
        >>> try:
        ...     check_logger(cfg)
        ... except ConfigError as error:
        ...     print(error)
        logger.name = 'tb': must be one of csv, tensorboard, wandb
    """
    check_bool(cfg, "logger.progress_bar")
    check_int(cfg, "logger.interval_frames", 0)
    name = OmegaConf.select(cfg, "logger.name", default="csv")
    if name not in LOGGER_BACKENDS:
        _fail("logger.name", name, f"must be one of {', '.join(LOGGER_BACKENDS)}")
    if name == "wandb":
        check_choice(cfg, "logger.mode", WANDB_MODES)
        project = _get(cfg, "logger.project")
        if not isinstance(project, str) or not re.fullmatch(r"[\w.-]{1,128}", project):
            _fail("logger.project", project, "must be a wandb project name (letters, digits, _ . -)")
    hint = logger_requirement(name)
    if hint is not None:
        _fail("logger.name", name, hint)


def _validate_algo(cfg):
    check_choice(cfg, "algo.name", ALGOS)
    name = cfg.algo.name
    check_range(cfg, "algo.gamma", 0.0, 1.0)
    if name in OFF_POLICY_ALGOS:
        _validate_off_policy(cfg)
        return
    check_range(cfg, "algo.entropy_coeff", 0.0)
    check_range(cfg, "algo.critic_coeff", 0.0)
    check_choice(cfg, "algo.loss_critic_type", LOSS_TYPES)
    if name == "reinforce":
        check_choice(cfg, "algo.return_type", RETURN_TYPES)
        check_bool(cfg, "algo.reset_on_reward")
        check_choice(cfg, "algo.baseline", BASELINES)
        check_range(cfg, "algo.running_mean_decay", 0.0, 1.0, high_open=True)
        check_bool(cfg, "algo.standardize")
        if cfg.collector.mode != "episodes":
            _fail("collector.mode", cfg.collector.mode, "algo=reinforce needs whole episodes: use collector.mode=episodes")
    check_bool(cfg, "algo.separate_losses")
    if name in ("a2c", "online_ac", "ppo"):
        check_choice(cfg, "algo.estimator", tuple(ESTIMATORS))
        check_range(cfg, "algo.lmbda", 0.0, 1.0)
        check_int(cfg, "algo.nstep", 1)
        check_choice(cfg, "algo.critic_target", CRITIC_TARGETS)
    if name == "ppo":
        check_range(cfg, "algo.clip_epsilon", 0.0, 1.0, low_open=True, high_open=True)
        check_range(cfg, "algo.clip_value", 0.0, low_open=True, optional=True)
        check_bool(cfg, "algo.normalize_advantage")
        check_int(cfg, "algo.epochs", 1)
        check_int(cfg, "algo.minibatch_size", 1)
        if cfg.collector.mode != "steps":
            _fail("collector.mode", cfg.collector.mode, "algo=ppo draws minibatches from fixed-size rollouts: use collector.mode=steps")
        batch = cfg.env.num_envs * cfg.collector.steps_per_env
        if cfg.algo.minibatch_size > batch:
            _fail(
                "algo.minibatch_size", cfg.algo.minibatch_size,
                f"must be at most the batch, env.num_envs x collector.steps_per_env = {batch}",
            )


def _validate_collector(cfg):
    """``collector=`` (the group's ``kind``): worker counts, and what cannot leave the trainer's process."""
    kind = cfg.collector.get("kind", "single")
    if kind not in COLLECTOR_KINDS:
        _fail("collector.kind", kind, f"must be one of {', '.join(COLLECTOR_KINDS)} (choose it with collector=<kind>)")
    if kind == "single":
        return
    check_int(cfg, "collector.workers", 1)
    for key in ("normalize_observations", "normalize_rewards"):
        if cfg.env.get(key, False):
            _fail(
                f"env.{key}", True,
                f"collector={kind} runs the envs in worker processes, where the normalisation statistics "
                "would stay (evaluation and checkpoints need them): use collector=single",
            )
    if kind == "ray":
        hint = missing_package("collector=ray", "ray", install='pip install "ray[default]"')
        if hint is not None:
            raise ConfigError(hint)


def _validate_off_policy(cfg):
    """algo=ddpg: continuous actions, two vector-input networks, the buffer and exploration fields."""
    if cfg.env.action_space != "continuous":
        _fail("algo.name", cfg.algo.name, f"DPG needs a continuous action space; env={cfg.env.name} has discrete actions")
    if cfg.network.name != "mlp":
        _fail("network.name", cfg.network.name, "algo=ddpg's Q(s, a) concatenates observation and action: use network=mlp")
    if cfg.network.shared_trunk is not False:
        _fail("network.shared_trunk", cfg.network.shared_trunk, "algo=ddpg trains separate actor and critic networks: use false")
    if cfg.collector.mode != "steps":
        _fail("collector.mode", cfg.collector.mode, "algo=ddpg collects env.num_envs x steps_per_env frames per batch: use steps")
    check_range(cfg, "algo.tau", 0.0, 1.0, low_open=True)
    check_choice(cfg, "algo.loss_function", LOSS_TYPES)
    check_bool(cfg, "algo.delay_actor")
    check_bool(cfg, "algo.delay_value")
    check_range(cfg, "algo.actor_lr", 0.0, low_open=True, optional=True)
    check_int(cfg, "algo.batch_size", 1)
    check_int(cfg, "algo.buffer_size", 1)
    check_choice(cfg, "algo.buffer_storage", BUFFER_STORAGES)
    buffer_dir = _get(cfg, "algo.buffer_dir")
    if buffer_dir is not None and not isinstance(buffer_dir, str):
        _fail("algo.buffer_dir", buffer_dir, "must be a folder path or null")
    check_bool(cfg, "algo.save_buffer")
    check_int(cfg, "algo.init_random_frames", 0)
    check_int(cfg, "algo.learning_starts", 0)
    if cfg.algo.learning_starts >= cfg.algo.buffer_size:
        _fail("algo.learning_starts", cfg.algo.learning_starts, f"must be below algo.buffer_size = {cfg.algo.buffer_size}")
    check_range(cfg, "algo.updates_per_frame", 0.0, low_open=True)
    check_choice(cfg, "algo.noise", NOISES)
    check_range(cfg, "algo.noise_sigma", 0.0)
    check_range(cfg, "algo.noise_sigma_end", 0.0, optional=True)
    check_int(cfg, "algo.noise_annealing_frames", 0)
    if cfg.algo.noise == "ou" and cfg.algo.noise_sigma_end is not None and cfg.algo.noise_sigma_end > cfg.algo.noise_sigma:
        _fail("algo.noise_sigma_end", cfg.algo.noise_sigma_end, f"noise=ou anneals down: must be at most algo.noise_sigma = {cfg.algo.noise_sigma}")
    check_range(cfg, "algo.ou_theta", 0.0, low_open=True)
    check_range(cfg, "algo.ou_dt", 0.0, low_open=True)


def _validate_env(cfg):
    check_choice(cfg, "env.backend", BACKENDS)
    check_choice(cfg, "env.action_space", ACTION_SPACES)
    check_int(cfg, "env.num_envs", 1)
    check_range(cfg, "env.solved_reward", optional=True)
    if cfg.env.backend in GYM_BACKENDS:
        for flag in ("normalize_observations", "normalize_rewards"):
            if cfg.env.get(flag) is not None:
                check_bool(cfg, f"env.{flag}")
        if cfg.env.get("reward_norm_gamma") is not None:
            check_range(cfg, "env.reward_norm_gamma", 0.0, 1.0)
        if cfg.env.get("vectorization") is not None:
            check_choice(cfg, "env.vectorization", VECTORIZATIONS)
    if cfg.env.backend == "pong":
        check_int(cfg, "env.frameskip", 1)
        check_range(cfg, "env.repeat_action_probability", 0.0, 1.0)
        subset = cfg.env.action_subset
        if not isinstance(subset, (list, ListConfig)) or len(subset) < 2 or not all(
            isinstance(a, int) and not isinstance(a, bool) and 0 <= a < PONG_ACTIONS for a in subset
        ):
            _fail("env.action_subset", subset, f"must list at least two of Pong's ALE actions 0..{PONG_ACTIONS - 1}")
    elif cfg.env.backend == "atari":
        from pg_modules.envs.factory import atari_game

        try:
            atari_game(cfg.env)  # env.game: a known ALE game
        except ValueError as error:
            raise ConfigError(str(error)) from None
        # the other atari keys are optional (defaults: pg_modules.envs.factory.ATARI_KEYS)
        for field, low in (("frameskip", 1), ("noop_max", 0), ("stack", 1), ("height", 1), ("width", 1),
                           ("max_episode_frames", 1), ("num_threads", 0)):
            if field in cfg.env:
                check_int(cfg, f"env.{field}", low)
        if "repeat_action_probability" in cfg.env:
            check_range(cfg, "env.repeat_action_probability", 0.0, 1.0)
        for flag in ("grayscale", "maxpool", "fire_reset", "episodic_life", "full_action_space", "reward_clipping"):
            if flag in cfg.env:
                check_bool(cfg, f"env.{flag}")
    else:
        if cfg.env.get("max_episode_steps") is not None:
            check_int(cfg, "env.max_episode_steps", 1)


def _validate_model(cfg):
    check_choice(cfg, "network.name", NETWORKS)
    if cfg.network.name == "mlp":
        hidden = cfg.network.hidden
        if not isinstance(hidden, (list, ListConfig)) or not all(
            isinstance(h, int) and not isinstance(h, bool) and h > 0 for h in hidden
        ):
            _fail("network.hidden", hidden, "must be a list of positive layer widths, e.g. [64, 64]")
        check_choice(cfg, "network.activation", tuple(ACTIVATIONS))
    else:
        check_int(cfg, "network.hidden", 1)
        backends = IMAGE_NETWORKS[cfg.network.name]
        if cfg.env.backend not in backends:
            frames = "stacks of 84x84 Atari frames" if cfg.network.name == "nature_cnn" else "80x80 frames"
            envs = " or ".join(f"env={backend}" for backend in backends)
            _fail("network.name", cfg.network.name, f"reads {frames}: use it with {envs}, or network=mlp for env={cfg.env.name}")

    check_choice(cfg, "head.name", HEADS)
    head, space = cfg.head.name, cfg.env.action_space
    if space == "discrete" and head not in DISCRETE_HEADS:
        _fail("head.name", head, f"is for continuous actions; env={cfg.env.name} has discrete actions: use one of {', '.join(DISCRETE_HEADS)}")
    if space == "continuous" and head not in CONTINUOUS_HEADS:
        _fail("head.name", head, f"is for discrete actions; env={cfg.env.name} has continuous actions: use one of {', '.join(CONTINUOUS_HEADS)}")
    if head == "bernoulli" and cfg.env.backend == "pong" and len(cfg.env.action_subset) != 2:
        _fail("head.name", head, f"chooses between exactly two actions; env.action_subset has {len(cfg.env.action_subset)}")
    if head == "gaussian":
        check_choice(cfg, "head.sigma", SIGMA_MODES)
        check_range(cfg, "head.init_sigma", 0.0, low_open=True)
        check_bool(cfg, "head.clip")
    check_bool(cfg, "network.shared_trunk")
    if cfg.network.shared_trunk and cfg.network.name == "mlp" and not cfg.network.hidden:
        _fail("network.hidden", cfg.network.hidden, "network.shared_trunk=true needs at least one hidden layer to share")


def _validate_optim(cfg):
    check_choice(cfg, "optim.name", OPTIMIZERS)
    check_range(cfg, "optim.lr", 0.0, low_open=True)
    if cfg.optim.name in ("adam", "rmsprop"):
        check_range(cfg, "optim.eps", 0.0, low_open=True)
    if cfg.optim.name == "rmsprop":
        check_range(cfg, "optim.alpha", 0.0, 1.0, high_open=True)
    check_range(cfg, "optim.max_grad_norm", 0.0, low_open=True, optional=True)
    check_bool(cfg, "optim.anneal_lr")

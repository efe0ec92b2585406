"""Checks a trainer makes once its env exists, before it builds or trains anything big: the env's
spaces suit the config's head and network, and the networks and the replay buffer fit in the
machine's memory (and a disk buffer on its disk). Each failure is one
:class:`~pg_modules.app.config.ConfigError` line naming the field, which ``train.py`` prints with
exit code 2.

Example:
    >>> from hydra import compose, initialize_config_dir
    >>> from pg_modules.app.builders.envs import make_env
    >>> from pg_modules.app.config import CONF_DIR
    >>> with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
    ...     cfg = compose("config", overrides=["env=cartpole", "env.id=Pendulum-v1"])
    >>> env = make_env(cfg.env, seed=0)
    >>> try:
    ...     check_env_fits(cfg, env)
    ... except ConfigError as error:
    ...     print(str(error).split(";")[0])
    env.id = 'Pendulum-v1': has continuous actions (BoundedContinuous)
"""

from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path

import torch
from torchrl.data import Binary, Categorical, MultiCategorical, MultiOneHot, OneHot

from pg_modules.app.algorithms import algorithm
from pg_modules.app.builders.modules import build_network
from pg_modules.app.config import ConfigError, fail
from pg_modules.app.run_folder import existing_ancestor, first_line
from pg_modules.modules.actors import CONTINUOUS_HEADS, DISCRETE_HEADS

__all__ = ["check_env_fits", "check_memory", "available_memory", "networks_bytes", "env_field", "observations_of"]

_DISCRETE_SPECS = (Categorical, OneHot, MultiCategorical, MultiOneHot, Binary)
#: bytes per parameter in training: the float32 value, its gradient and Adam's two moments
TRAINING_BYTES_PER_PARAMETER = 16


def env_field(cfg) -> tuple[str, object]:
    """Returns the field that names the env and its value: ``env.game`` where the config has
    one (the Atari backend), else ``env.id``.

    Example:
        >>> from omegaconf import OmegaConf
        >>> env_field(OmegaConf.create({"env": {"id": "CartPole-v1"}}))
        ('env.id', 'CartPole-v1')
    """
    if cfg.env.get("game"):
        return "env.game", cfg.env.game
    return "env.id", cfg.env.get("id")


def _observation_shape(env) -> tuple[int, ...] | None:
    observation = env.observation_spec.get("observation", None)
    return None if observation is None else tuple(observation.shape[len(env.batch_size) :])


def observations_of(cfg, env) -> str:
    """Returns ``"<env field>=<name>'s observations of shape (...)"``, for messages."""
    field, name = env_field(cfg)
    shape = _observation_shape(env)
    return f"{field}={name}'s observations" + ("" if shape is None else f" of shape {shape}")


def check_env_fits(cfg, env) -> None:
    """The built ``env``'s action space suits ``head`` (discrete or continuous, as
    ``env.action_space`` says) and its observations are what ``network`` reads (float vectors
    or frames; not integer codes such as FrozenLake's state index).

    Args:
        cfg: the run config.
        env: the training env (TorchRL ``EnvBase``).

    Raises:
        ConfigError: one line naming ``env.id`` (or ``env.game``) and what would fit.
    """
    field, name = env_field(cfg)
    action_spec = env.full_action_spec[env.action_keys[0]] if len(env.action_keys) == 1 else None
    if action_spec is not None:
        discrete = isinstance(action_spec, _DISCRETE_SPECS)
        head = cfg.head.name
        kind = "discrete" if discrete else "continuous"
        heads = DISCRETE_HEADS if discrete else CONTINUOUS_HEADS
        if head not in heads or cfg.env.action_space != kind:
            fail(
                field,
                name,
                f"has {kind} actions ({type(action_spec).__name__}); env={cfg.env.name}'s head={head} and "
                f"env.action_space={cfg.env.action_space} are for {'continuous' if discrete else 'discrete'} ones: "
                f"use env.action_space={kind} head={heads[0]} (or an env config for this env)",
            )
        if head == "bernoulli" and discrete and _actions(action_spec) != 2:
            fail(field, name, f"has {_actions(action_spec)} actions; head=bernoulli chooses between two: use head=categorical")
    observation = env.observation_spec.get("observation", None)
    shape = () if observation is None else observation.shape[len(env.batch_size) :]
    # integer vectors or scalars are codes (frames of integers, 2-D and up, are images: the networks cast them)
    if observation is not None and not observation.dtype.is_floating_point and len(shape) <= 1:
        fail(
            field,
            name,
            f"observes {observation.dtype} values of shape {tuple(shape)} (integer codes, such as a state index): "
            f"network={cfg.network.name} reads float vectors or frames; "
            "use an env with Box observations",
        )


def _actions(spec) -> int:
    """The number of actions of a discrete spec (one-hot: its last dimension)."""
    return int(spec.space.n) if hasattr(spec, "space") and hasattr(spec.space, "n") else int(spec.shape[-1])


def available_memory(device: torch.device) -> int | None:
    """Bytes the run can still allocate on ``device``: CUDA's free memory, else the system's
    ``MemAvailable`` (``/proc/meminfo``); ``None`` where it cannot be told."""
    if device.type == "cuda":
        return torch.cuda.mem_get_info(device)[0]
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def networks_bytes(cfg, env) -> int:
    """Training memory of the networks, about: one network of ``network`` built on the meta
    device (no memory) for the env's observation, times the actor and critic (and DDPG's two
    target copies), times :data:`TRAINING_BYTES_PER_PARAMETER`.

    Raises:
        ConfigError: the network cannot take the env's observations (frames too small for its
            convolutions).
    """
    shape = _observation_shape(env)
    if shape is None:
        return 0
    try:
        with torch.device("meta"):
            net = build_network(cfg.network, shape, 1)
    except (RuntimeError, ValueError) as error:  # frames too small for the convolutions, say
        first = first_line(error)
        raise ConfigError(f"network.name = {cfg.network.name!r}: cannot take {observations_of(cfg, env)}: {first}") from None
    parameters = sum(p.numel() for p in net.parameters())
    networks = 3 if algorithm(cfg.algo.name).off_policy else 2  # + the off-policy targets: values only (a quarter each)
    return parameters * networks * TRAINING_BYTES_PER_PARAMETER


def _buffer_bytes(cfg, env) -> int:
    """A DDPG replay buffer's bytes: ``algo.buffer_size`` rows of observation, next
    observation, action, reward and flags."""
    observation = env.observation_spec.get("observation", None)
    if observation is None:
        return 0
    per_env = len(env.batch_size)
    obs = math.prod(observation.shape[per_env:]) * observation.dtype.itemsize
    action = math.prod(env.action_spec.shape[per_env:]) * env.action_spec.dtype.itemsize
    return cfg.algo.buffer_size * (2 * obs + action + 4 * 4)


def _gb(n: float) -> str:
    return f"{n / 1e9:.1f} GB"


def check_memory(cfg, env, device: torch.device) -> None:
    """The networks (and an in-memory replay buffer) fit in ``device``'s free memory, a disk
    replay buffer on its disk.

    Raises:
        ConfigError: one line naming ``network.hidden`` or ``algo.buffer_size``, what they need
            and what the machine has.
    """
    free = available_memory(device)
    need = networks_bytes(cfg, env)
    if free is not None and need > free:
        fail(
            "network.hidden",
            list(cfg.network.hidden) if hasattr(cfg.network.hidden, "__len__") else cfg.network.hidden,
            f"the networks need about {_gb(need)} to train (parameters, gradients, optimizer state), "
            f"{device.type} has {_gb(free)} free: use smaller layers",
        )
    if not algorithm(cfg.algo.name).off_policy:
        return
    buffer = _buffer_bytes(cfg, env)
    if cfg.algo.buffer_storage == "memory":
        if free is not None and buffer + need > free:
            fail(
                "algo.buffer_size",
                cfg.algo.buffer_size,
                f"the replay buffer needs about {_gb(buffer)} of memory, {device.type} has {_gb(free - need)} free "
                "beside the networks: use a smaller buffer, or algo.buffer_storage=disk",
            )
        return
    folder = existing_ancestor(cfg.algo.buffer_dir or tempfile.gettempdir())
    disk_free = shutil.disk_usage(folder).free
    if buffer > disk_free:
        fail(
            "algo.buffer_size",
            cfg.algo.buffer_size,
            f"the disk replay buffer needs about {_gb(buffer)}, {folder} has {_gb(disk_free)} free: "
            "use a smaller buffer or another algo.buffer_dir",
        )

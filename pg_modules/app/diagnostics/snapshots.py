"""The policy snapshots to diagnose: the fresh policy ``train.py`` starts from, and a checkpoint's.

Example:
    >>> from omegaconf import OmegaConf
    >>> read_snapshot(OmegaConf.create({"diagnostics": {"checkpoint": None}})) is None
    True
"""

from __future__ import annotations

from typing import Any, cast

import torch
from omegaconf import DictConfig, OmegaConf

from pg_modules.app.algorithms import algorithm, build_loss, build_model, critic_kind
from pg_modules.app.builders.envs import make_env, make_eval_env
from pg_modules.app.config.fields import ConfigError
from pg_modules.app.diagnostics.schema import checkpoint_file
from pg_modules.app.trainers.checkpoint import load_checkpoint
from pg_modules.envs.normalization import load_normalization_state_dict

__all__ = ["read_snapshot", "check_snapshot_config", "snapshot_env", "fresh_snapshot", "load_snapshot"]


def read_snapshot(cfg: DictConfig) -> dict | None:
    """The loaded ``diagnostics.checkpoint`` (on the CPU), checked against ``cfg``; ``None`` without one.

    Raises:
        ConfigError: the file cannot be read, or its run does not fit ``cfg`` (:func:`check_snapshot_config`).
    """
    checkpoint = cfg.diagnostics.checkpoint
    if checkpoint is None:
        return None
    try:
        saved = load_checkpoint(checkpoint_file(checkpoint), map_location="cpu")
    except Exception as error:  # noqa: BLE001 - any unreadable file is a config error here
        raise ConfigError(f"diagnostics.checkpoint = {checkpoint!r}: cannot be read: {str(error).splitlines()[0]}") from None
    check_snapshot_config(cfg, saved)
    return saved


def check_snapshot_config(cfg: DictConfig, saved: dict) -> None:
    """Check that the checkpoint's run fits this config.

    The same env, action space, network and head, and a stochastic policy (else :class:`ConfigError`
    naming ``diagnostics.checkpoint``); with ``diagnostics.critic=checkpoint``, a V(s) critic.

    Args:
        cfg: the diagnostics config.
        saved: the loaded checkpoint.
    """
    where = f"diagnostics.checkpoint = {cfg.diagnostics.checkpoint!r}"
    trained = saved.get("config")
    if not isinstance(trained, dict) or "algo" not in trained:
        raise ConfigError(f"{where}: not a train.py checkpoint (no config in it)")
    if algorithm(trained["algo"]["name"]).off_policy:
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
        if critic_kind(OmegaConf.create(trained["algo"]), trained["env"]["action_space"]) != "state_value":
            raise ConfigError(
                f"diagnostics.critic = 'checkpoint': the checkpoint's algo={trained['algo']['name']} "
                f"(baseline {trained['algo'].get('baseline')!r}) has no V(s) critic: use diagnostics.critic=fit"
            )


def snapshot_env(cfg: DictConfig, seed: int, normalization: dict | None):
    """The env to collect on: raw rewards, observation statistics frozen (the checkpoint's ``normalization``)."""
    num_envs = cfg.diagnostics.num_envs or cfg.env.num_envs
    if not cfg.env.get("normalize_observations", False):
        return make_env(cfg.env, seed=seed, num_envs=num_envs, evaluation=True)
    train_env = make_env(cfg.env, seed=seed, num_envs=1)
    if normalization:
        load_normalization_state_dict(train_env, normalization)
    return make_eval_env(cfg.env, train_env, seed=seed, num_envs=num_envs)


def fresh_snapshot(cfg: DictConfig):
    """``(actor, env)``: the policy ``train.py`` starts from with ``cfg``'s ``seed``, and the env to collect on.

    The same parameters as the trainer's (its seeding and builder), in float32.
    """
    torch.manual_seed(cfg.seed)
    env = snapshot_env(cfg, cfg.seed, None)
    actor, _ = build_model(cfg, env, "cpu", torch.float32)
    return actor, env


def load_snapshot(saved: dict, env, *, where: str = "checkpoint"):
    """``(actor, critic)`` of a train.py checkpoint on ``env``, loaded as a resume loads it.

    The model of the checkpoint's own config, built by the trainer's builders and loaded through
    its loss's state dict.

    Args:
        saved: the loaded checkpoint.
        env: the env the model is built for.
        where: the name of the checkpoint in an error message.

    Returns:
        ``(actor, critic)``; ``critic`` is ``None`` when the algo trains none.

    Example:
        >>> from hydra import compose, initialize_config_dir
        >>> from pg_modules.app.config import CONF_DIR
        >>> with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        ...     cfg = compose("config", overrides=["algo=a2c"])
        >>> env = make_env(cfg.env, num_envs=2)
        >>> actor, critic = build_model(cfg, env)
        >>> saved = {"config": OmegaConf.to_container(cfg, resolve=True), "loss": build_loss(cfg.algo, actor, critic).state_dict()}
        >>> loaded, loaded_critic = load_snapshot(saved, env)
        >>> all(torch.equal(a, b) for a, b in zip(loaded.parameters(), actor.parameters()))
        True
    """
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

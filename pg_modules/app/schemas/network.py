"""Schemas of the ``network`` group (one per ``network.name``) and the ``head`` group (one per
``head.name``), in the schema language of :mod:`pg_modules.app.config.fields`.

The cross-field rules: an image network needs the pixel env backend it reads, a head must suit
the env's action space (Bernoulli: exactly two actions), and a shared trunk needs a layer.

Example:
    >>> from hydra import compose, initialize_config_dir
    >>> from pg_modules.app.config import CONF_DIR, ConfigError
    >>> with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
    ...     cfg = compose("config", overrides=["env=pendulum", "head=categorical"])
    >>> try:
    ...     HEAD.check(cfg)
    ... except ConfigError as error:
    ...     print(error)
    head.name = 'categorical': is for discrete actions; env=pendulum has continuous actions: use one of gaussian, tanh_normal
"""

from __future__ import annotations

import math

from pg_modules.app.builders.modules import NETWORKS
from pg_modules.app.config.fields import Bool, Choice, Int, IntList, Options, Real, Schema, fail, per_option
from pg_modules.modules.actors import CONTINUOUS_HEADS, DISCRETE_HEADS, HEADS, SIGMA_MODES
from pg_modules.modules.networks import ACTIVATIONS, MLP_INITS

__all__ = ["NETWORK", "HEAD", "IMAGE_NETWORKS", "check_model"]

#: networks that read frames, and the pixel env backends each one is for
IMAGE_NETWORKS = {
    "karpathy": ("pong",),
    "atari_cnn": ("pong",),
    "nature_cnn": ("atari", "pong"),  # 4x84x84 stacks (or Pong's 80x80 frames)
}


def _reads_frames(cfg):
    name = cfg.network.name
    backends = IMAGE_NETWORKS[name]
    if cfg.env.backend not in backends:
        frames = "stacks of 84x84 Atari frames" if name == "nature_cnn" else "80x80 frames"
        envs = " or ".join(f"env={backend}" for backend in backends)
        fail("network.name", name, f"reads {frames}: use it with {envs}, or network=mlp for env={cfg.env.name}")


def _trunk_has_a_layer(cfg):
    if cfg.network.shared_trunk and not cfg.network.hidden:
        fail("network.hidden", cfg.network.hidden, "network.shared_trunk=true needs at least one hidden layer to share")


_IMAGE = Schema("network", (Int("hidden", 1), Bool("shared_trunk")), (_reads_frames,))
NETWORK = Options(
    "network",
    "name",
    per_option(
        "network",
        NETWORKS,
        {
            "mlp": Schema(
                "network",
                (
                    IntList("hidden", 1, math.inf, allowed="must be a list of positive layer widths, e.g. [64, 64]"),
                    Choice("activation", tuple(ACTIVATIONS)),
                    Choice("init", MLP_INITS, if_present=True),
                    Bool("shared_trunk"),
                ),
                (_trunk_has_a_layer,),
            ),
            **dict.fromkeys(IMAGE_NETWORKS, _IMAGE),
        },
    ),
)


def _suits_the_actions(cfg):
    head, space = cfg.head.name, cfg.env.action_space
    if space == "discrete" and head not in DISCRETE_HEADS:
        fail(
            "head.name",
            head,
            f"is for continuous actions; env={cfg.env.name} has discrete actions: use one of {', '.join(DISCRETE_HEADS)}",
        )
    if space == "continuous" and head not in CONTINUOUS_HEADS:
        fail(
            "head.name",
            head,
            f"is for discrete actions; env={cfg.env.name} has continuous actions: use one of {', '.join(CONTINUOUS_HEADS)}",
        )


def _two_actions(cfg):
    subset = cfg.env.get("action_subset")
    if cfg.env.backend == "pong" and subset is not None and len(subset) != 2:
        fail("head.name", "bernoulli", f"chooses between exactly two actions; env.action_subset has {len(subset)}")


HEAD = Options(
    "head",
    "name",
    per_option(
        "head",
        HEADS,
        {
            "bernoulli": Schema("head", (), (_two_actions,)),
            "gaussian": Schema("head", (Choice("sigma", SIGMA_MODES), Real("init_sigma", 0.0, low_open=True), Bool("clip"))),
        },
    ),
    common=Schema("head", (), (_suits_the_actions,)),
)


def check_model(cfg) -> None:
    """Check the ``network`` and ``head`` groups of ``cfg`` (:data:`NETWORK`, then :data:`HEAD`).

    Args:
        cfg: a run config.

    Example:
        >>> from omegaconf import OmegaConf
        >>> from pg_modules.app.config import ConfigError
        >>> cfg = OmegaConf.create({"env": {"name": "pong", "backend": "atari", "action_space": "discrete"},
        ...                         "network": {"name": "karpathy", "hidden": 200, "shared_trunk": False}, "head": {"name": "categorical"}})
        >>> try:
        ...     check_model(cfg)
        ... except ConfigError as error:
        ...     print(error)
        network.name = 'karpathy': reads 80x80 frames: use it with env=pong, or network=mlp for env=pong
    """
    NETWORK.check(cfg)
    HEAD.check(cfg)

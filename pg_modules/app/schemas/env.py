"""Schema of the ``env`` group, one per ``env.backend`` (``gym``, ``gym_wrapper``, ``pong``,
``atari``), in the schema language of :mod:`pg_modules.app.config.fields`.

Besides the types and ranges: a gym backend's ``env.id`` must be a registered gymnasium id (one
line naming the closest ids otherwise), ``env.vectorization=vector_entry_point`` needs an env
that has one, Pong's ``env.action_subset`` lists ALE actions, ``env.game`` is an ALE game, and
the observation/reward normalisation is the gym backends' only.

Example:
    >>> from omegaconf import OmegaConf
    >>> from pg_modules.app.config.fields import ConfigError
    >>> try:
    ...     check_gym_id(OmegaConf.create({"env": {"id": "CartPol-v1"}}))
    ... except ConfigError as error:
    ...     print(error)
    env.id = 'CartPol-v1': is not a registered gymnasium env id; close matches: CartPole-v1, CartPole-v0, phys2d/CartPole-v1
"""

from __future__ import annotations

import difflib
import importlib

import gymnasium as gym

from pg_modules.app.builders.envs import BACKENDS, GYM_BACKENDS, NORM_KEYS, atari_game, env_requirement
from pg_modules.app.config.fields import (
    Bool,
    Choice,
    ConfigError,
    Int,
    IntList,
    Options,
    Real,
    Schema,
    Str,
    fail,
    get,
    per_option,
)
from pg_modules.envs.gym_vector import VECTORIZATIONS

__all__ = ["ENV", "ACTION_SPACES", "PONG_ACTIONS", "check_gym_id"]

ACTION_SPACES = ("discrete", "continuous")
#: ALE Pong's minimal action set: NOOP, FIRE, RIGHT (up), LEFT (down), RIGHTFIRE, LEFTFIRE
PONG_ACTIONS = 6


def _spec(env_id: str):
    """gymnasium's spec of ``env_id`` (``module:Name-v0`` imports the module first; ``ALE/``
    ids register ale_py's envs)."""
    if ":" in env_id:
        module, env_id = env_id.split(":", 1)
        try:
            importlib.import_module(module)
        except ImportError as error:
            raise gym.error.Error(f"module {module} does not import ({error})") from None
    if env_id.startswith("ALE/"):
        try:
            import ale_py

            gym.register_envs(ale_py)
        except ImportError:
            pass
    return gym.spec(env_id)


def check_gym_id(cfg):
    """``env.id`` is a gymnasium id that ``gymnasium.make`` knows (a string; close matches
    named when it is not)."""
    env_id = get(cfg, "env.id")
    if not isinstance(env_id, str) or not env_id:
        fail("env.id", env_id, "must be a gymnasium env id such as CartPole-v1")
    try:
        return _spec(env_id)
    except gym.error.Error as error:
        close = difflib.get_close_matches(env_id, list(gym.registry), n=3, cutoff=0.6)
        hint = f"; close matches: {', '.join(close)}" if close else f" ({str(error).splitlines()[0]})"
        fail("env.id", env_id, f"is not a registered gymnasium env id{hint}")


def _env_installed(cfg):
    """What the env needs beyond gymnasium imports (MuJoCo, Box2D, ale-py and its ROMs): one line
    naming the package and how to install it (:func:`pg_modules.app.builders.envs.env_requirement`)."""
    hint = env_requirement(cfg.env)
    if hint is not None:
        raise ConfigError(hint)


def _vectorization(cfg):
    if cfg.env.get("vectorization") == "vector_entry_point":
        spec = check_gym_id(cfg)
        if spec.vector_entry_point is None:
            fail("env.vectorization", "vector_entry_point", f"{spec.id} has no gymnasium vector entry point: use auto or sync")


def _no_normalisation(cfg):
    for key in NORM_KEYS:
        if cfg.env.get(key, False):
            fail(
                f"env.{key}",
                cfg.env[key],
                f"is for the gym backends ({', '.join(GYM_BACKENDS)}), not env.backend={cfg.env.backend}",
            )


def _atari_game(cfg):
    try:
        atari_game(cfg.env)  # env.game: a known ALE game
    except ValueError as error:
        raise ConfigError(str(error)) from None


def _atari_no_subset(cfg):
    subset = cfg.env.get("action_subset")
    if subset is not None:
        fail(
            "env.action_subset",
            subset,
            "env.backend=atari plays the game's minimal action set: use null (or env=pong's own backend)",
        )


def _distinct_actions(cfg):
    subset = cfg.env.action_subset
    if len(set(subset)) != len(subset):
        fail("env.action_subset", subset, "lists an ALE action twice: each action once (the head would have two outputs for it)")


_GYM = Schema(
    "env",
    (
        Str("id"),
        Choice("vectorization", VECTORIZATIONS, optional=True, if_present=True),
        Int("max_episode_steps", 1, optional=True, if_present=True),
        *(Bool(key, optional=True, if_present=True) for key in NORM_KEYS),
        Real("reward_norm_gamma", 0.0, 1.0, optional=True, if_present=True),
        Bool("reward_clipping", if_present=True),
    ),
    (check_gym_id, _vectorization),
)
_PONG = Schema(
    "env",
    (
        Str("id"),
        Int("frameskip", 1),
        Real("repeat_action_probability", 0.0, 1.0),
        IntList(
            "action_subset",
            0,
            PONG_ACTIONS - 1,
            min_len=2,
            allowed=f"must list at least two of Pong's ALE actions 0..{PONG_ACTIONS - 1}",
        ),
    ),
    (check_gym_id, _no_normalisation, _distinct_actions),
)
# the atari keys are optional (defaults: pg_modules.app.builders.envs.ATARI_KEYS)
_ATARI = Schema(
    "env",
    (
        *(
            Int(key, low, if_present=True)
            for key, low in (
                ("frameskip", 1),
                ("noop_max", 0),
                ("stack", 1),
                ("height", 1),
                ("width", 1),
                ("max_episode_frames", 1),
                ("num_threads", 0),
            )
        ),
        Real("repeat_action_probability", 0.0, 1.0, if_present=True),
        *(
            Bool(flag, if_present=True)
            for flag in (
                "grayscale",
                "maxpool",
                "fire_reset",
                "episodic_life",
                "full_action_space",
                "reward_clipping",
            )
        ),
    ),
    (_atari_game, _atari_no_subset, _no_normalisation),
    also=("game", "id", "action_subset"),  # env.game (else env.id) names the ROM; env=pong's action_subset must be null
)
ENV = Options(
    "env",
    "backend",
    per_option("env", BACKENDS, {**dict.fromkeys(GYM_BACKENDS, _GYM), "pong": _PONG, "atari": _ATARI}),
    common=Schema(
        "env",
        (Str("name"), Choice("action_space", ACTION_SPACES), Int("num_envs", 1), Real("solved_reward", optional=True)),
        (_env_installed,),  # before the option's checks, which import ale_py for ALE ids and games
    ),
)

"""The one env factory: an ``env`` config in, a batched TorchRL env out.

Backends (``env.backend``):

* ``gym`` (default for gymnasium ids): :class:`~pg_modules.envs.gym_vector.GymVectorEnv`, a lean
  TorchRL env over a gymnasium vector env with autoreset disabled: gymnasium's numpy
  ``CartPoleVectorEnv`` for CartPole (``env.vectorization: auto``), ``num_envs`` copies in a
  ``SyncVectorEnv`` otherwise (``env.vectorization: sync`` forces that). It computes
  ``episode_reward`` / ``step_count`` itself, no transforms on the hot path.
* ``gym_wrapper``: the stock path, TorchRL's :class:`~torchrl.envs.GymWrapper` over a
  ``SyncVectorEnv`` (same-step autoreset) + :class:`~torchrl.envs.RewardSum` +
  :class:`~torchrl.envs.StepCounter` (+ :class:`~torchrl.envs.DoubleToFloat` for float64
  observations). Same entries; on the same ``SyncVectorEnv`` seeds and actions it gives the
  same data as ``gym`` with ``vectorization: sync`` until the first step where *all* sub-envs end
  together (``GymWrapper`` then resets every sub-env a second time).
* ``pong``: ALE Pong from pixels with Karpathy's preprocessing and the UP/DOWN action
  subset (:func:`pg_modules.envs.pong.make_pong_env`).
* ``atari``: any ALE game (``env.game``: ``Pong``, ``Breakout``, ``MontezumaRevenge``, ...) in the
  standard setup, :class:`~pg_modules.envs.ale.AleVectorEnv` over ale_py's native vector env:
  its C++ code does the no-op starts, FIRE reset, frameskip with max-pool, 84x84 grayscale and
  the 4-frame stack; sticky actions (ALE v5, p = 0.25); raw rewards (``env.reward_clipping`` is
  for the trainer, which clips inside the losses). ``env.episodic_life`` (training env only; the
  evaluation env plays whole games): ``terminated`` at each lost life, ``game_over`` at the end of
  the game, ``episode_reward`` / ``step_count`` over the whole game. Keys (all optional but
  ``game``, defaults in brackets): ``frameskip`` [4], ``repeat_action_probability`` [0.25],
  ``noop_max`` [30], ``stack`` [4], ``height`` / ``width`` [84], ``grayscale`` [true],
  ``maxpool`` [true], ``episodic_life`` [false], ``fire_reset`` [true],
  ``max_episode_frames`` [108000], ``num_threads`` [0: one per core], ``full_action_space``
  [false]; ``id: ALE/<Game>-v5`` may stand for ``game``.

Every env has batch size ``[num_envs]``, an ``"observation"`` entry, ``("next", "reward")``
``[N, 1]``, ``done``/``terminated``/``truncated`` ``[N, 1]`` and ``episode_reward`` /
``step_count`` (root: before the step, ``"next"``: after it; 0 at a reset).

Optional env-config keys, read with ``cfg.get`` (gym backends): ``max_episode_steps`` (None:
the registered limit), ``vectorization`` (``"auto"``), ``normalize_observations`` (False),
``clip_observations`` (10.0), ``normalize_rewards`` (False), ``reward_norm_gamma`` (0.99),
``clip_rewards`` (10.0), ``reward_scale`` (1.0); see :mod:`pg_modules.envs.normalization`.
An evaluation env comes from :func:`make_eval_env`: frozen training statistics, raw rewards.

Example:
    >>> from omegaconf import OmegaConf
    >>> cfg = OmegaConf.create({"backend": "gym", "id": "CartPole-v1", "num_envs": 2,
    ...                         "max_episode_steps": None})
    >>> env = make_env(cfg, seed=0)
    >>> type(env).__name__, env.rollout(3)["observation"].shape
    ('GymVectorEnv', torch.Size([2, 3, 4]))
    >>> type(make_env(OmegaConf.merge(cfg, {"backend": "gym_wrapper"}))).__name__
    'TransformedEnv'
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch
from torchrl.envs import Compose, DoubleToFloat, EnvBase, GymWrapper, RewardSum, StepCounter, TransformedEnv

from pg_modules.envs.ale import NATIVE_SETTINGS
from pg_modules.envs.gym_vector import GymVectorEnv
from pg_modules.envs.normalization import normalization_transforms, share_normalization

__all__ = [
    "ATARI_KEYS",
    "BACKENDS",
    "GYM_BACKENDS",
    "GYM_EXTRAS",
    "atari_game",
    "atari_settings",
    "env_requirement",
    "make_env",
    "make_eval_env",
]

#: ``env.backend`` values; ``gym`` and ``gym_wrapper`` take any gymnasium id
BACKENDS = ("gym", "gym_wrapper", "pong", "atari")
GYM_BACKENDS = ("gym", "gym_wrapper")

#: the gym backends' observation and reward normalisation switches (``env.<key>``)
NORM_KEYS = ("normalize_observations", "normalize_rewards")


def make_env(
    cfg,
    *,
    seed: int = 0,
    num_envs: int | None = None,
    device: str | torch.device = "cpu",
    evaluation: bool = False,
    render: bool = False,
) -> EnvBase:
    """Builds the env described by an ``env`` config node.

    Args:
        cfg: the ``env`` config node (module docstring).
        seed (int, optional): the env's seed. Defaults to 0.
        num_envs (int, optional): overrides ``cfg.num_envs`` (the evaluation env uses its own count).
        device (str or torch.device, optional): the env's device. Defaults to ``"cpu"``.
        evaluation (bool, optional): the normalisation transforms of an evaluation env (observation
            statistics frozen, no reward normalisation), and an ``atari`` env without episodic life;
            prefer :func:`make_eval_env`, which also hands it the training statistics. Defaults to ``False``.
        render (bool, optional): gym backends, for videos (:mod:`pg_modules.app.video`): the gymnasium
            envs are made with ``render_mode="rgb_array"`` in a ``SyncVectorEnv`` (``env.vectorization``
            ignored: gymnasium's numpy CartPole does not render per sub-env). Defaults to ``False``.

    Returns:
        A batched TorchRL env of batch size ``[num_envs]``, seeded.

    Example:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"backend": "atari", "game": "Breakout", "num_envs": 2, "episodic_life": True})
        >>> train, evaluation = make_env(cfg, seed=0), make_env(cfg, seed=1, evaluation=True)
        >>> train.game, train.episodic_life, evaluation.episodic_life
        ('breakout', True, False)
    """
    num_envs = cfg.num_envs if num_envs is None else num_envs
    if cfg.backend in GYM_BACKENDS:
        max_steps = cfg.get("max_episode_steps", None)
        if cfg.backend == "gym":
            env_kwargs: dict[str, Any] = {"render_mode": "rgb_array"} if render else {}  # for gymnasium.make
            env = GymVectorEnv(
                cfg.id,
                num_envs,
                max_episode_steps=max_steps,
                vectorization="sync" if render else cfg.get("vectorization", "auto") or "auto",
                device=device,
                **env_kwargs,
            )
        else:
            env = _gym_wrapper_env(cfg.id, num_envs, max_steps, device, render=render)
        transforms = normalization_transforms(cfg, evaluation=evaluation)
        if transforms:
            env = (
                env.append_transform(Compose(*transforms))
                if isinstance(env, TransformedEnv)
                else TransformedEnv(env, Compose(*transforms))
            )
        env.set_seed(seed)
        return env
    if cfg.backend == "pong":
        for key in NORM_KEYS:
            if cfg.get(key, False):
                raise ValueError(f"env.{key} is for the gym backends, not {cfg.backend!r}")
        from pg_modules.envs.pong import make_pong_env

        env = make_pong_env(
            env_id=cfg.id,
            num_envs=num_envs,
            seed=seed,
            frameskip=cfg.frameskip,
            repeat_action_probability=cfg.repeat_action_probability,
            action_subset=tuple(cfg.action_subset),
            device=device,
        )
        return env  # seeded by make_pong_env
    if cfg.backend == "atari":
        for key in NORM_KEYS:
            if cfg.get(key, False):
                raise ValueError(f"env.{key} is for the gym backends, not {cfg.backend!r}")
        env = _atari_env(cfg, num_envs, device, evaluation)
        env.set_seed(seed)
        return env
    raise ValueError(f"env.backend must be one of {BACKENDS}, got {cfg.backend!r}")


def make_eval_env(
    cfg,
    train_env: EnvBase | None,
    *,
    seed: int,
    num_envs: int | None = None,
    device: str | torch.device = "cpu",
    render: bool = False,
) -> EnvBase:
    """An evaluation env for ``train_env``: the same env, rewards left raw, observations normalised with the training statistics.

    Args:
        cfg: the ``env`` config node.
        train_env (EnvBase or None): the training env whose observation statistics the evaluation
            env shares (tensors, frozen: always the current ones); ``None``: a fresh env's.
        seed (int): the evaluation env's seed.
        num_envs (int, optional): overrides ``cfg.num_envs``.
        device (str or torch.device, optional): the env's device. Defaults to ``"cpu"``.
        render (bool, optional): see :func:`make_env`. Defaults to ``False``.

    Returns:
        The evaluation env.

    Example:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"backend": "gym", "id": "Pendulum-v1", "num_envs": 2,
        ...                         "normalize_observations": True, "normalize_rewards": True})
        >>> train = make_env(cfg, seed=0)
        >>> evaluation = make_eval_env(cfg, train, seed=1, num_envs=3)
        >>> [type(t).__name__ for t in evaluation.transform], evaluation.transform[0].frozen
        (['ObservationRunningNorm'], True)
        >>> evaluation.transform[0].mean is train.transform[0].mean
        True
    """
    env = make_env(cfg, seed=seed, num_envs=num_envs, device=device, evaluation=True, render=render)
    if cfg.get("normalize_observations", False) and train_env is not None:
        share_normalization(env, train_env)
    return env


def _gym_wrapper_env(env_id: str, num_envs: int, max_episode_steps: int | None, device, render: bool = False) -> EnvBase:
    kwargs = {"render_mode": "rgb_array"} if render else {}

    def make():
        return gym.make(env_id, max_episode_steps=max_episode_steps, **kwargs)

    vector_env = gym.vector.SyncVectorEnv([make] * num_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    env = GymWrapper(vector_env, device=device, categorical_action_encoding=True)
    transforms = [RewardSum(), StepCounter()]
    if env.observation_spec["observation"].dtype == torch.float64:
        transforms.insert(0, DoubleToFloat())
    # GymWrapper of a vector env is already a TransformedEnv: extend it rather than nest
    return env.append_transform(Compose(*transforms))


#: optional ``env`` keys of the ``atari`` backend (:class:`~pg_modules.envs.ale.AleVectorEnv`
#: keyword arguments of the same names) and their defaults
ATARI_KEYS = {**NATIVE_SETTINGS, "episodic_life": False}


#: gymnasium env families that need a package beyond gymnasium: (entry-point prefix, the module
#: to import, how to install it)
_ALE_INSTALL = "pip install ale-py"
GYM_EXTRAS = (
    ("gymnasium.envs.mujoco", "mujoco", 'pip install "gymnasium[mujoco]"'),
    ("gymnasium.envs.box2d", "Box2D", 'pip install "gymnasium[box2d]"'),
    ("ale_py", "ale_py", _ALE_INSTALL),
)


def env_requirement(cfg) -> str | None:
    """What the env of an ``env`` config node needs and is not installed, for the config validator.

    MuJoCo for the MuJoCo envs (``env=inverted_pendulum|hopper|halfcheetah``), Box2D for the Box2D
    ones, ale-py for ``env=pong|atari`` (and ``ALE/...`` ids), and the ROM file of the ALE game.

    Args:
        cfg: the ``env`` config node.

    Returns:
        ``None`` when all is installed (or the id or game name is unknown: :func:`make_env` and
        :func:`atari_game` report those), else one line naming what is missing and how to install it.

    Example:
        >>> from omegaconf import OmegaConf
        >>> import sys
        >>> hopper = OmegaConf.create({"name": "hopper", "backend": "gym", "id": "Hopper-v5"})
        >>> env_requirement(hopper) is None  # gymnasium[mujoco] is a dependency of pg_modules
        True
        >>> import mujoco
        >>> sys.modules["mujoco"] = None  # as if it were not installed
        >>> env_requirement(hopper)
        'env=hopper (Hopper-v5) needs mujoco, which does not import (import of mujoco halted; None in sys.modules): pip install "gymnasium[mujoco]"'
        >>> sys.modules["mujoco"] = mujoco
    """
    from pg_modules.utils import missing_package

    backend = cfg.get("backend", None)
    name = cfg.get("name", None)
    if backend in GYM_BACKENDS:
        env_id = cfg.get("id", None)
        if not isinstance(env_id, str):
            return None
        what = f"env={name} ({env_id})" if name else f"env.id={env_id}"
        if env_id.startswith("ALE/"):  # registered by ale_py itself: gym.spec cannot look it up without it
            return missing_package(what, "ale_py", install=_ALE_INSTALL)
        try:
            entry_point = gym.spec(env_id).entry_point
        except (gym.error.Error, ImportError):  # not a registered id: the validator's id check says so
            return None
        if not isinstance(entry_point, str):
            return None
        for prefix, module, install in GYM_EXTRAS:
            if entry_point.startswith(prefix):
                return missing_package(what, module, install=install)
        return None
    if backend not in ("pong", "atari"):
        return None
    what = f"env={name}" if name else f"env.backend={backend}"
    hint = missing_package(what, "ale_py", install=_ALE_INSTALL)
    if hint is not None:
        return hint
    from pg_modules.envs.ale_games import ale_game_name, missing_rom

    try:
        rom = atari_game(cfg) if backend == "atari" else ale_game_name(cfg.get("id", None))
    except ValueError:
        return None
    rom_hint = missing_rom(rom)
    return None if rom_hint is None else f"{what}: {rom_hint}"


def atari_game(cfg) -> str:
    """The ALE ROM id of an ``atari`` env config: ``env.game``, else ``env.id``.

    Args:
        cfg: the ``env`` config node.

    Returns:
        The ROM id; a ``ValueError`` naming ``env.game`` when it is not an ALE game (or names
        another game than ``env.id``).

    Example:
        >>> from omegaconf import OmegaConf
        >>> atari_game(OmegaConf.create({"backend": "atari", "id": "ALE/MsPacman-v5"}))
        'ms_pacman'
    """
    from pg_modules.envs.ale_games import ale_game_name, game_hint

    key = "id" if cfg.get("game", None) is None and cfg.get("id", None) is not None else "game"
    game = cfg.get(key, None)
    try:
        rom = ale_game_name(game)
    except ValueError:
        raise ValueError(f"env.{key} = {game!r}: {game_hint(game)}") from None
    env_id = cfg.get("id", None)
    if key == "game" and env_id is not None:  # e.g. env=pong's id merged with env=atari's game
        try:
            other = ale_game_name(env_id)
        except ValueError:
            other = None
        if other != rom:
            raise ValueError(f"env.game = {game!r}: env.id = {env_id!r} names another game; set env.game only")
    return rom


def atari_settings(cfg) -> dict[str, Any]:
    """The :class:`~pg_modules.envs.ale.AleVectorEnv` keyword arguments of an ``atari`` env config.

    Args:
        cfg: the ``env`` config node.

    Returns:
        Every key of :data:`ATARI_KEYS`: the config's value, or the default where it is absent or null.

    Example:
        >>> from omegaconf import OmegaConf
        >>> settings = atari_settings(OmegaConf.create({"game": "Breakout", "stack": 2, "noop_max": None}))
        >>> settings["stack"], settings["noop_max"]
        (2, 30)
    """
    return {key: (default if cfg.get(key, None) is None else cfg.get(key)) for key, default in ATARI_KEYS.items()}


def _atari_env(cfg, num_envs: int, device, evaluation: bool) -> EnvBase:
    from pg_modules.envs.ale import AleVectorEnv

    kwargs = atari_settings(cfg)
    if evaluation:
        kwargs["episodic_life"] = False  # evaluation plays whole games: done == game over
    return AleVectorEnv(atari_game(cfg), num_envs, device=device, **kwargs)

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

import gymnasium as gym
import torch
from torchrl.envs import Compose, DoubleToFloat, EnvBase, GymWrapper, RewardSum, StepCounter, TransformedEnv

from pg_modules.envs.gym_vector import GymVectorEnv
from pg_modules.envs.normalization import normalization_transforms, share_normalization

__all__ = ["BACKENDS", "GYM_BACKENDS", "make_env", "make_eval_env"]

#: ``env.backend`` values; ``gym`` and ``gym_wrapper`` take any gymnasium id
BACKENDS = ("gym", "gym_wrapper", "pong")
GYM_BACKENDS = ("gym", "gym_wrapper")

_NORM_KEYS = ("normalize_observations", "normalize_rewards")


def make_env(
    cfg,
    *,
    seed: int = 0,
    num_envs: int | None = None,
    device: str | torch.device = "cpu",
    evaluation: bool = False,
) -> EnvBase:
    """Build the env described by ``cfg`` (an ``env`` config node), seeded with ``seed``.

    ``num_envs`` overrides ``cfg.num_envs`` (the evaluation env uses its own count).
    ``evaluation=True`` builds the normalisation transforms of an evaluation env (observation
    statistics frozen, no reward normalisation); prefer :func:`make_eval_env`, which also hands
    it the training statistics.
    """
    num_envs = cfg.num_envs if num_envs is None else num_envs
    if cfg.backend in GYM_BACKENDS:
        max_steps = cfg.get("max_episode_steps", None)
        if cfg.backend == "gym":
            env = GymVectorEnv(
                cfg.id,
                num_envs,
                max_episode_steps=max_steps,
                vectorization=cfg.get("vectorization", "auto") or "auto",
                device=device,
            )
        else:
            env = _gym_wrapper_env(cfg.id, num_envs, max_steps, device)
        transforms = normalization_transforms(cfg, evaluation=evaluation)
        if transforms:
            env = env.append_transform(Compose(*transforms)) if isinstance(env, TransformedEnv) else TransformedEnv(env, Compose(*transforms))
        env.set_seed(seed)
        return env
    if cfg.backend == "pong":
        for key in _NORM_KEYS:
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
    raise ValueError(f"env.backend must be one of {BACKENDS}, got {cfg.backend!r}")


def make_eval_env(
    cfg, train_env: EnvBase, *, seed: int, num_envs: int | None = None, device: str | torch.device = "cpu"
) -> EnvBase:
    """An evaluation env for ``train_env``: the same env, observation normalisation frozen on the
    *training* statistics (shared tensors: always the current ones), rewards left raw.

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
    env = make_env(cfg, seed=seed, num_envs=num_envs, device=device, evaluation=True)
    if cfg.get("normalize_observations", False):
        share_normalization(env, train_env)
    return env


def _gym_wrapper_env(env_id: str, num_envs: int, max_episode_steps: int | None, device) -> EnvBase:
    def make():
        return gym.make(env_id, max_episode_steps=max_episode_steps)

    vector_env = gym.vector.SyncVectorEnv([make] * num_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    env = GymWrapper(vector_env, device=device, categorical_action_encoding=True)
    transforms = [RewardSum(), StepCounter()]
    if env.observation_spec["observation"].dtype == torch.float64:
        transforms.insert(0, DoubleToFloat())
    # GymWrapper of a vector env is already a TransformedEnv: extend it rather than nest
    return env.append_transform(Compose(*transforms))

"""The one env factory: an ``env`` config in, a batched TorchRL env out.

Backends:

* ``gym``: any gymnasium id (classic control, MuJoCo ...), ``num_envs`` copies in a
  gymnasium ``SyncVectorEnv`` (same-step autoreset) wrapped by TorchRL's
  :class:`~torchrl.envs.GymWrapper`; float64 observations become float32.
* ``pong``: ALE Pong from pixels with Karpathy's preprocessing and the UP/DOWN action
  subset (:func:`pg_modules.envs.pong.make_pong_env`).

Every env has batch size ``[num_envs]``, an ``"observation"`` entry, and
``("next", "episode_reward")`` / ``("next", "step_count")`` from
:class:`~torchrl.envs.RewardSum` and :class:`~torchrl.envs.StepCounter`.

Example:
    >>> from omegaconf import OmegaConf
    >>> cfg = OmegaConf.create({"backend": "gym", "id": "CartPole-v1", "num_envs": 2,
    ...                         "max_episode_steps": None})
    >>> env = make_env(cfg, seed=0)
    >>> env.rollout(3)["observation"].shape
    torch.Size([2, 3, 4])
"""

from __future__ import annotations

import gymnasium as gym
import torch
from torchrl.envs import Compose, DoubleToFloat, EnvBase, GymWrapper, RewardSum, StepCounter

__all__ = ["BACKENDS", "make_env"]

BACKENDS = ("gym", "pong")


def make_env(cfg, *, seed: int = 0, num_envs: int | None = None, device: str | torch.device = "cpu") -> EnvBase:
    """Build the env described by ``cfg`` (an ``env`` config node), seeded with ``seed``.

    ``num_envs`` overrides ``cfg.num_envs`` (the evaluation env uses its own count).
    """
    num_envs = cfg.num_envs if num_envs is None else num_envs
    if cfg.backend == "gym":
        env = _gym_env(cfg.id, num_envs, cfg.get("max_episode_steps"), device)
        env.set_seed(seed)
        return env
    if cfg.backend == "pong":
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


def _gym_env(env_id: str, num_envs: int, max_episode_steps: int | None, device) -> EnvBase:
    def make():
        return gym.make(env_id, max_episode_steps=max_episode_steps)

    vector_env = gym.vector.SyncVectorEnv([make] * num_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    env = GymWrapper(vector_env, device=device, categorical_action_encoding=True)
    transforms = [RewardSum(), StepCounter()]
    if env.observation_spec["observation"].dtype == torch.float64:
        transforms.insert(0, DoubleToFloat())
    # GymWrapper of a vector env is already a TransformedEnv: extend it rather than nest
    return env.append_transform(Compose(*transforms))

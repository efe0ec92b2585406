"""Environments: a lean gymnasium vector env (:class:`GymVectorEnv`), a lean env over ale_py's
native Atari vector env (:class:`AleVectorEnv`, any ALE game), running normalisation transforms,
and Pong from pixels.

Example:
    >>> from pg_modules.envs import GymVectorEnv
    >>> env = GymVectorEnv("CartPole-v1", num_envs=2)
    >>> env.reset()["observation"].shape
    torch.Size([2, 4])
    >>> env.close()
"""

from pg_modules.envs.ale import AleVectorEnv
from pg_modules.envs.ale_games import ale_game_name
from pg_modules.envs.gym_vector import CartPoleMaskedReset, GymVectorEnv, make_vector_env
from pg_modules.envs.normalization import (
    ObservationRunningNorm,
    RewardRunningScale,
    load_normalization_state_dict,
    normalization_state_dict,
    normalization_transforms,
    share_normalization,
)
from pg_modules.envs.pong import ActionSubset, FrameDifference, KarpathyPreprocess, make_pong_env

__all__ = [
    "ActionSubset",
    "AleVectorEnv",
    "CartPoleMaskedReset",
    "FrameDifference",
    "GymVectorEnv",
    "KarpathyPreprocess",
    "ObservationRunningNorm",
    "RewardRunningScale",
    "ale_game_name",
    "load_normalization_state_dict",
    "make_pong_env",
    "make_vector_env",
    "normalization_state_dict",
    "normalization_transforms",
    "share_normalization",
]

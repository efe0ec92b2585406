"""Environments: one factory from the env config (:func:`make_env`), a lean gymnasium vector env,
a lean env over ale_py's native Atari vector env (:class:`AleVectorEnv`, any ALE game), running
normalisation transforms, and Pong from pixels.

Example:
    >>> from pg_modules.envs import make_env, BACKENDS
    >>> BACKENDS
    ('gym', 'gym_wrapper', 'pong', 'atari')
"""

from pg_modules.envs.ale import AleVectorEnv, ale_game_name
from pg_modules.envs.factory import BACKENDS, GYM_BACKENDS, make_env, make_eval_env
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
    "BACKENDS",
    "GYM_BACKENDS",
    "CartPoleMaskedReset",
    "FrameDifference",
    "GymVectorEnv",
    "KarpathyPreprocess",
    "ObservationRunningNorm",
    "RewardRunningScale",
    "ale_game_name",
    "load_normalization_state_dict",
    "make_env",
    "make_eval_env",
    "make_pong_env",
    "make_vector_env",
    "normalization_state_dict",
    "normalization_transforms",
    "share_normalization",
]

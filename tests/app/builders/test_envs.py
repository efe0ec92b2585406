"""make_env: backend names, optional config keys, the env the repo's own configs build."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from torchrl.envs import GymWrapper, TransformedEnv

from pg_modules.app.builders.envs import BACKENDS, GYM_BACKENDS, make_env, make_eval_env
from pg_modules.envs import CartPoleMaskedReset, GymVectorEnv

CONF = Path(__file__).resolve().parents[3] / "conf" / "env"


def test_backend_names():
    assert BACKENDS == ("gym", "gym_wrapper", "pong", "atari")
    assert GYM_BACKENDS == ("gym", "gym_wrapper")
    from pg_modules.app.schemas.env import ENV

    # the env schema has one option per backend, this very tuple
    assert tuple(ENV.options) == BACKENDS


def test_minimal_config_and_defaults():
    # only backend/id/num_envs are required; the optional keys default (no normalisation)
    env = make_env(OmegaConf.create({"backend": "gym", "id": "CartPole-v1", "num_envs": 3}), seed=0)
    assert isinstance(env, GymVectorEnv) and isinstance(env._env, CartPoleMaskedReset)
    env = make_env(OmegaConf.create({"backend": "gym", "id": "CartPole-v1", "num_envs": 3, "vectorization": "sync"}))
    assert type(env._env).__name__ == "SyncVectorEnv"
    env = make_env(OmegaConf.create({"backend": "gym", "id": "Pendulum-v1", "num_envs": 2}), num_envs=5)
    assert env.batch_size == (5,)
    ref = make_env(OmegaConf.create({"backend": "gym_wrapper", "id": "CartPole-v1", "num_envs": 2}))
    assert isinstance(ref, TransformedEnv) and isinstance(ref.base_env, GymWrapper)


def test_max_episode_steps():
    for vectorization in ("auto", "sync"):
        for backend in GYM_BACKENDS:
            c = OmegaConf.create(
                {"backend": backend, "id": "CartPole-v1", "num_envs": 2, "max_episode_steps": 7, "vectorization": vectorization}
            )
            td = make_env(c, seed=0).rollout(30, break_when_any_done=False)
            assert td["next", "step_count"].max().item() <= 7


def test_bad_backend_and_pong_normalisation():
    with pytest.raises(ValueError, match="env.backend"):
        make_env(OmegaConf.create({"backend": "nope", "id": "CartPole-v1", "num_envs": 1}))
    with pytest.raises(ValueError, match="normalize_observations"):
        make_env(OmegaConf.create({"backend": "pong", "id": "ALE/Pong-v5", "num_envs": 1, "normalize_observations": True}))


def test_eval_env_without_normalisation_is_plain():
    c = OmegaConf.create({"backend": "gym", "id": "CartPole-v1", "num_envs": 2})
    train = make_env(c, seed=0)
    evaluation = make_eval_env(c, train, seed=1, num_envs=4)
    assert isinstance(evaluation, GymVectorEnv) and evaluation.batch_size == (4,)


@pytest.mark.parametrize("name", ["cartpole", "pendulum", "halfcheetah"])
def test_repo_env_configs(name):
    """The gym env configs of conf/env build the lean backend and step."""
    c = OmegaConf.load(CONF / f"{name}.yaml")
    env = make_env(c, seed=0, num_envs=2)
    assert isinstance(env, GymVectorEnv) == (c.backend == "gym")
    td = env.rollout(5, break_when_any_done=False)
    assert td["next", "reward"].shape == (2, 5, 1) and td["observation"].dtype == torch.float32

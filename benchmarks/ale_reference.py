"""Reference backends of the ALE envs: the TorchRL ``GymWrapper`` paths that
:class:`pg_modules.envs.ale.AleVectorEnv` and :func:`pg_modules.envs.pong.make_pong_env` replace.

They run only in the benchmarks (``ale_env_rate.py``, ``pong_pipeline.py``, ``pong_raw_rate.py``)
and in the tests that check the lean envs give the same data (``tests/envs/test_ale.py``,
``tests/envs/test_pong.py``), so they live here, not in the package.

* :func:`ale_gym_wrapper_env`: :class:`~torchrl.envs.GymWrapper` over a same-step autoreset
  vector env (the native ALE one, or a ``SyncVectorEnv``), with :class:`FullResetVecGymEnvTransform`
  and, with ``episode_stats``, :class:`~torchrl.envs.RewardSum` + :class:`~torchrl.envs.StepCounter`;
* :func:`make_ale_vector_env`: the raw native vector env of :func:`~pg_modules.envs.pong.make_pong_env`'s settings;
* :func:`make_pong_base_env` / :func:`make_pong_env`: Pong over one of :data:`PONG_BACKENDS`:
  ``"ale_vector"`` (the package's env), ``"gymnasium"`` (a ``SyncVectorEnv`` of
  ``gymnasium.make(env_id)``: the true final frame at a done step) or ``"ale_vector_gym_wrapper"``
  (the native env in ``GymWrapper``: exactly the data of ``"ale_vector"``).

Example:
    >>> from benchmarks.ale_reference import make_pong_env
    >>> a, b = make_pong_env(num_envs=2, seed=0), make_pong_env(num_envs=2, seed=0, backend="ale_vector_gym_wrapper")
    >>> set(a.rollout(3).keys(True, True)) == set(b.rollout(3).keys(True, True))
    True
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.envs import Compose, EnvBase, ExcludeTransform, GymWrapper, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.transforms import VecGymEnvTransform

from pg_modules.envs import pong
from pg_modules.envs.ale import RAW_FRAMES, AleVectorEnv, make_native_vector_env
from pg_modules.envs.pong import ActionSubset, FrameDifference, KarpathyPreprocess

__all__ = [
    "PONG_BACKENDS",
    "FullResetVecGymEnvTransform",
    "ale_gym_wrapper_env",
    "make_ale_vector_env",
    "make_pong_base_env",
    "make_pong_env",
]

#: ``backend`` values of :func:`make_pong_base_env` / :func:`make_pong_env`
PONG_BACKENDS = ("ale_vector", "gymnasium", "ale_vector_gym_wrapper")


class FullResetVecGymEnvTransform(VecGymEnvTransform):
    """TorchRL's :class:`~torchrl.envs.transforms.VecGymEnvTransform` that forgets the last step on full resets.

    TorchRL's version treats a ``reset()`` without ``"_reset"`` that follows a step where only some
    sub-envs were done as a partial reset: the vector env is really reset, but the observations of
    the sub-envs that were not done are overwritten with their pre-reset values (torchrl 0.15).
    """

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if tensordict is None or tensordict.get("_reset", None) is None:
            self._memo.clear()
        return super()._reset(tensordict, tensordict_reset)


def ale_gym_wrapper_env(vector_env, *, seed: int | None = None, device="cpu", episode_stats: bool = True) -> EnvBase:
    """TorchRL's :class:`~torchrl.envs.GymWrapper` over a same-step autoreset vector env.

    Args:
        vector_env: the gymnasium (or native ALE) vector env, ``autoreset_mode=SAME_STEP``.
        seed (int, optional): seeds the env when given. Defaults to ``None``.
        device: the env's device. Defaults to ``"cpu"``.
        episode_stats (bool, optional): append :class:`~torchrl.envs.RewardSum` and
            :class:`~torchrl.envs.StepCounter`. Defaults to ``True``.

    Returns:
        A :class:`~torchrl.envs.TransformedEnv`; the ALE info entries (``lives``, ``frame_number``,
        ...) stay in its output. At a done step ``("next", "observation")`` is the vector env's
        ``final_obs`` and the next root observation the reset one, as with ``AleVectorEnv``.
    """
    wrapper = GymWrapper(vector_env, categorical_action_encoding=True, device=device)
    # GymWrapper returns TransformedEnv(wrapper, VecGymEnvTransform()); swap in the fixed transform
    transforms = [FullResetVecGymEnvTransform()]
    if episode_stats:
        transforms += [RewardSum(), StepCounter()]
    env = TransformedEnv(wrapper.base_env, Compose(*transforms) if len(transforms) > 1 else transforms[0])
    if seed is not None:
        env.set_seed(seed)
    return env


def make_ale_vector_env(
    *,
    env_id: str = "ALE/Pong-v5",
    num_envs: int = 16,
    frameskip: int = 4,
    repeat_action_probability: float = 0.25,
    max_episode_frames: int = 108_000,
    num_threads: int = 0,
):
    """The raw native ALE vector env of ``make_pong_env``'s settings, no TorchRL.

    Like ``gymnasium.make(env_id)``, the raw RGB last frame of each frameskip: observations uint8
    ``[num_envs, 1, 210, 160, 3]``, ``autoreset_mode=SAME_STEP``. Not seeded: call ``reset(seed=...)``.

    Returns:
        An :class:`ale_py.vector_env.AtariVectorEnv`.
    """
    return make_native_vector_env(
        env_id,
        num_envs,
        frameskip=frameskip,
        repeat_action_probability=repeat_action_probability,
        max_episode_frames=max_episode_frames,
        num_threads=num_threads,
        **RAW_FRAMES,
    )


def make_pong_base_env(
    *,
    env_id: str = "ALE/Pong-v5",
    num_envs: int = 16,
    seed: int | None = 0,
    frameskip: int = 4,
    repeat_action_probability: float = 0.25,
    max_episode_frames: int = 108_000,
    num_threads: int = 0,
    backend: str = "ale_vector",
    device: torch.device | str | None = "cpu",
) -> EnvBase:
    """The untransformed batched Pong env of ``backend`` (one of :data:`PONG_BACKENDS`).

    ``"ale_vector"``: the package's base env, :meth:`AleVectorEnv.raw` (observation uint8
    ``[num_envs, 1, 210, 160, 3]``, ``"episode_reward"`` and ``"step_count"``). ``"gymnasium"``: a
    ``SyncVectorEnv`` of ``gymnasium.make(env_id, ...)`` (observation ``[num_envs, 210, 160, 3]``)
    and ``"ale_vector_gym_wrapper"``: the native env, both in :func:`ale_gym_wrapper_env` without
    episode statistics, the ALE info entries kept.

    Returns:
        The env, seeded with ``seed`` (sub-env ``i``: ``seed + i``) unless ``None``.
    """
    import gymnasium as gym

    if backend == "ale_vector":
        settings = dict(frameskip=frameskip, repeat_action_probability=repeat_action_probability)
        settings.update(max_episode_frames=max_episode_frames, num_threads=num_threads)
        return AleVectorEnv.raw(env_id, num_envs, game_over_entry=False, seed=seed, device=device, **settings)
    if backend == "ale_vector_gym_wrapper":
        venv = make_ale_vector_env(
            env_id=env_id,
            num_envs=num_envs,
            frameskip=frameskip,
            repeat_action_probability=repeat_action_probability,
            max_episode_frames=max_episode_frames,
            num_threads=num_threads,
        )
    elif backend == "gymnasium":
        import ale_py

        gym.register_envs(ale_py)

        def _make():
            return gym.make(
                env_id,
                frameskip=frameskip,
                repeat_action_probability=repeat_action_probability,
                max_num_frames_per_episode=max_episode_frames,
            )

        venv = gym.vector.SyncVectorEnv([_make] * num_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    else:
        raise ValueError(f"Unknown backend {backend!r}: use one of {PONG_BACKENDS}.")
    return ale_gym_wrapper_env(venv, seed=seed, device=device, episode_stats=False)


def make_pong_env(
    *,
    backend: str = "ale_vector",
    action_subset: Sequence[int] = (3, 2),
    observation_dtype: torch.dtype = torch.int8,
    **base_kwargs,
) -> EnvBase:
    """Karpathy's Pong of :func:`pg_modules.envs.pong.make_pong_env` over ``backend``.

    ``"ale_vector"`` is the package's :func:`~pg_modules.envs.pong.make_pong_env`. The GymWrapper
    backends get the same transforms plus :class:`~torchrl.envs.RewardSum`,
    :class:`~torchrl.envs.StepCounter` and an :class:`~torchrl.envs.ExcludeTransform` of the ALE
    info entries, for the same output keys.

    Args:
        backend (str, optional): one of :data:`PONG_BACKENDS`. Defaults to ``"ale_vector"``.
        action_subset (sequence of int, optional): ALE action ids exposed. Defaults to ``(3, 2)``.
        observation_dtype (torch.dtype, optional): dtype of the difference frames. Defaults to ``torch.int8``.
        **base_kwargs: :func:`make_pong_base_env`'s other arguments.

    Returns:
        A :class:`~torchrl.envs.TransformedEnv` with ``batch_size=[num_envs]``.
    """
    if backend == "ale_vector":
        return pong.make_pong_env(action_subset=action_subset, observation_dtype=observation_dtype, **base_kwargs)
    base = make_pong_base_env(backend=backend, **base_kwargs)
    transforms = Compose(
        KarpathyPreprocess(stacked=backend != "gymnasium", dtype=observation_dtype),
        FrameDifference(),
        ActionSubset(action_subset),
        RewardSum(),
        StepCounter(),
    )
    # drop the info entries of the vector env (lives, frame numbers, ...)
    info_keys = [k for k in base.observation_spec.keys() if k != "observation"]
    if info_keys:
        transforms.append(ExcludeTransform(*info_keys))
    return TransformedEnv(base, transforms, auto_unwrap=True)

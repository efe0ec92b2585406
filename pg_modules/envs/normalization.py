"""Running observation normalisation and reward scaling as TorchRL transforms (SB3 ``VecNormalize`` maths).

* :class:`ObservationRunningNorm`: ``clip((obs - mean) / sqrt(var + eps), -clip, clip)`` with the
  running mean/variance of every observation the env emits (all sub-envs pooled; the statistics
  of a step's batch are merged with the parallel-variance formula, count starting at ``1e-4``,
  as SB3's ``RunningMeanStd``). The observations of a step update the statistics before they are
  normalised; at a partial reset, only the reset sub-envs' observations count.
* :class:`RewardRunningScale`: ``clip(reward / sqrt(var(R) + eps), -clip, clip)`` where ``R`` is each
  sub-env's running discounted return ``R = gamma * R + reward`` (zeroed when its episode ends):
  a scaling, not a centring, so the sign and the "alive bonus" of rewards are kept.

Why not :class:`~torchrl.envs.VecNorm` / ``VecNormV2`` (torchrl 0.15): ``VecNorm`` without
``new_api`` is the deprecated v1; ``VecNormV2`` keeps per-sub-env statistics unless
``reduce_batch_dims=True`` (and warns that batched envs are "experimental"), uses an
exponential moving average (``decay=0.9999``) rather than the whole history, standardises
rewards by centring them (which changes the incentives of survival-bonus tasks such as the MuJoCo
locomotion envs), and counts the observations of the sub-envs that are *not* reset again at every
partial reset. :class:`~torchrl.envs.ObservationNorm` has no running statistics.

The statistics are registered buffers (``float64``), so they are in the transform's (and the
:class:`~torchrl.envs.TransformedEnv`'s) ``state_dict``; :func:`normalization_state_dict` /
:func:`load_normalization_state_dict` save and restore every normalisation transform of an env,
and :func:`share_normalization` gives an evaluation env frozen views of the training statistics.

Example:
    >>> import torch
    >>> from torchrl.envs import TransformedEnv
    >>> from pg_modules.envs.gym_vector import GymVectorEnv
    >>> env = TransformedEnv(GymVectorEnv("Pendulum-v1", 4), ObservationRunningNorm())
    >>> _ = env.set_seed(0)
    >>> td = env.rollout(50, break_when_any_done=False)
    >>> norm = env.transform
    >>> float(norm.count) > 200, bool(td["next", "observation"].abs().max() <= norm.clip)
    (True, True)
    >>> sorted(env.state_dict())
    ['count', 'mean', 'var']
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import Compose, EnvBase, Transform, TransformedEnv
from torchrl.envs.transforms.utils import _get_reset

__all__ = [
    "ObservationRunningNorm",
    "RewardRunningScale",
    "update_running_stats",
    "load_normalization_state_dict",
    "normalization_state_dict",
    "normalization_transforms",
    "share_normalization",
]


@torch.no_grad()
def update_running_stats(mean: torch.Tensor, var: torch.Tensor, count: torch.Tensor, x: torch.Tensor) -> None:
    """Merge the samples ``x`` (``[n, *mean.shape]``) into running ``mean``/``var``/``count``, in place.

    The parallel-variance update of SB3's ``RunningMeanStd`` (population variance; start it at
    mean 0, var 1, count 1e-4).

    Example:
        >>> mean, var, count = torch.zeros(2, dtype=torch.float64), torch.ones(2, dtype=torch.float64), torch.tensor(1e-4, dtype=torch.float64)
        >>> x = torch.randn(1000, 2, dtype=torch.float64) * 3 + 1
        >>> update_running_stats(mean, var, count, x[:400]); update_running_stats(mean, var, count, x[400:])
        >>> torch.allclose(mean, x.mean(0), atol=1e-5), torch.allclose(var, x.var(0, correction=0), atol=1e-4)
        (True, True)
    """
    x = x.to(mean.dtype).reshape(-1, *mean.shape)
    n = x.shape[0]
    if n == 0:
        return
    batch_mean = x.mean(0)
    batch_var = x.var(0, correction=0)
    delta = batch_mean - mean
    total = count + n
    m2 = var * count + batch_var * n + delta.square() * count * n / total
    mean.add_(delta * n / total)
    var.copy_(m2 / total)
    count.copy_(total)


def _stat_buffers(module: torch.nn.Module, prefix: str, shape) -> None:
    module.register_buffer(f"{prefix}mean", torch.zeros(tuple(shape), dtype=torch.float64))
    module.register_buffer(f"{prefix}var", torch.ones(tuple(shape), dtype=torch.float64))
    module.register_buffer(f"{prefix}count", torch.tensor(1e-4, dtype=torch.float64))


class ObservationRunningNorm(Transform):
    """Normalises ``"observation"`` (or ``in_key``) with running statistics, then clips it.

    Args:
        in_key: the observation key. Defaults to ``"observation"``.
        clip: bound of the normalised values (``None``: no clipping). Defaults to 10 (SB3's ``clip_obs``).
        epsilon: added to the variance. Defaults to 1e-8.
        frozen: if ``True`` the statistics are used but never updated (evaluation envs).
        shape: feature shape of the observation; defaults to the parent env's spec (sized when
            the transform is attached to an env).

    The statistics are the float64 buffers ``mean``, ``var`` (feature shape) and ``count``.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from pg_modules.envs.gym_vector import GymVectorEnv
        >>> env = TransformedEnv(GymVectorEnv("CartPole-v1", 2), ObservationRunningNorm(clip=5.0))
        >>> env.observation_spec["observation"].space.high.max().item(), env.transform.mean.shape
        (5.0, torch.Size([4]))
    """

    def __init__(
        self,
        in_key="observation",
        *,
        clip: float | None = 10.0,
        epsilon: float = 1e-8,
        frozen: bool = False,
        shape: Sequence[int] | None = None,
    ):
        super().__init__(in_keys=[in_key], out_keys=[in_key])
        self.clip = None if clip is None else float(clip)
        self.epsilon = float(epsilon)
        self.frozen = frozen
        _stat_buffers(self, "", () if shape is None else shape)
        self._sized = shape is not None

    def set_container(self, container) -> None:
        super().set_container(container)
        parent = self.parent
        if parent is not None and not self._sized:
            spec = parent.full_observation_spec[self.in_keys[0]]
            _stat_buffers(self, "", spec.shape[len(parent.batch_size) :])
            self._sized = True

    @torch.no_grad()
    def _normalize(self, obs: torch.Tensor, update_mask: torch.Tensor | None) -> torch.Tensor:
        if not self._sized:
            _stat_buffers(self, "", obs.shape[1:])
            self._sized = True
        if not self.frozen:
            update_running_stats(self.mean, self.var, self.count, obs if update_mask is None else obs[update_mask])
        dtype = obs.dtype if obs.is_floating_point() else torch.float32
        out = (obs - self.mean.to(dtype)) / (self.var + self.epsilon).sqrt().to(dtype)
        if self.clip is not None:
            out = out.clamp(-self.clip, self.clip)
        return out

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        key = self.in_keys[0]
        obs = next_tensordict.get(key, None)
        if obs is not None:
            next_tensordict.set(key, self._normalize(obs, None))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        reset = None
        if tensordict is not None and "_reset" in tensordict.keys():
            reset = _get_reset("_reset", tensordict)
            if bool(reset.all()):
                reset = None
        key = self.in_keys[0]
        obs = tensordict_reset.get(key, None)
        if obs is not None:
            tensordict_reset.set(key, self._normalize(obs, reset))
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Outside an env: normalise (never update) the observation of ``tensordict``."""
        frozen, self.frozen = self.frozen, True
        try:
            obs = tensordict.get(self.in_keys[0], None)
            if obs is not None:
                tensordict.set(self.in_keys[0], self._normalize(obs, None))
        finally:
            self.frozen = frozen
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        key = self.in_keys[0]
        spec = observation_spec[key]
        dtype = spec.dtype if spec.dtype.is_floating_point else torch.float32
        if self.clip is None:
            observation_spec[key] = Unbounded(shape=spec.shape, dtype=dtype, device=spec.device)
        else:
            observation_spec[key] = Bounded(low=-self.clip, high=self.clip, shape=spec.shape, dtype=dtype, device=spec.device)
        return observation_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(keys={self.in_keys}, clip={self.clip}, frozen={self.frozen})"


class RewardRunningScale(Transform):
    """Divides the reward by the running standard deviation of the discounted return, then clips it.

    Args:
        gamma: discount of the running return (use the algorithm's). Defaults to 0.99.
        clip: bound of the scaled reward (``None``: no clipping). Defaults to 10 (SB3's ``clip_reward``).
        epsilon: added to the variance. Defaults to 1e-8.
        frozen: if ``True`` the statistics are used but never updated.

    State: float64 buffers ``return_mean``/``return_var``/``return_count`` (the statistics, in the
    ``state_dict``) and the per-sub-env running return (not saved: it restarts at 0, as at a new
    episode). ``episode_reward`` of :class:`~pg_modules.envs.gym_vector.GymVectorEnv` stays the raw return.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from pg_modules.envs.gym_vector import GymVectorEnv
        >>> env = TransformedEnv(GymVectorEnv("Pendulum-v1", 2), RewardRunningScale(gamma=0.99))
        >>> _ = env.set_seed(0)
        >>> td = env.rollout(100, break_when_any_done=False)
        >>> raw_return = td["next", "episode_reward"][:, -1]
        >>> bool((td["next", "reward"].sum(1) != raw_return).all()), float(env.transform.return_count) > 199
        (True, True)
    """

    def __init__(self, gamma: float = 0.99, *, clip: float | None = 10.0, epsilon: float = 1e-8, frozen: bool = False):
        super().__init__(in_keys=["reward"], out_keys=["reward"])
        self.gamma = float(gamma)
        self.clip = None if clip is None else float(clip)
        self.epsilon = float(epsilon)
        self.frozen = frozen
        _stat_buffers(self, "return_", ())
        self._returns: torch.Tensor | None = None

    @torch.no_grad()
    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        reward = next_tensordict.get("reward")
        if self._returns is None or self._returns.shape != reward.shape:
            self._returns = torch.zeros(reward.shape, dtype=torch.float64, device=reward.device)
        self._returns = self._returns * self.gamma + reward.to(torch.float64)
        if not self.frozen:
            update_running_stats(self.return_mean, self.return_var, self.return_count, self._returns)
        scaled = (reward.to(torch.float64) / (self.return_var + self.epsilon).sqrt()).to(reward.dtype)
        if self.clip is not None:
            scaled = scaled.clamp(-self.clip, self.clip)
        next_tensordict.set("reward", scaled)
        done = next_tensordict.get("done", None)
        if done is not None:
            self._returns = self._returns.masked_fill(done.reshape(self._returns.shape), 0.0)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if self._returns is not None:
            if tensordict is not None and "_reset" in tensordict.keys():
                reset = _get_reset("_reset", tensordict)
                mask = reset.reshape(*reset.shape, *([1] * (self._returns.ndim - reset.ndim)))
                self._returns = self._returns.masked_fill(mask, 0.0)
            else:
                self._returns = torch.zeros_like(self._returns)
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("RewardRunningScale is stateful (running returns): use it inside a TransformedEnv")

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        return reward_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(gamma={self.gamma}, clip={self.clip}, frozen={self.frozen})"


_NORM_TYPES = (ObservationRunningNorm, RewardRunningScale)


def normalization_transforms(cfg, *, evaluation: bool = False) -> list[Transform]:
    """The normalisation transforms an ``env`` config asks for (possibly none).

    Keys (read with ``cfg.get``): ``normalize_observations`` (False), ``clip_observations`` (10.0),
    ``normalize_rewards`` (False), ``reward_norm_gamma`` (0.99), ``clip_rewards`` (10.0),
    ``reward_scale`` (1.0: a constant factor, TorchRL's :class:`~torchrl.envs.RewardScaling`).
    ``evaluation=True`` leaves the reward ones out (evaluation reads the raw ``episode_reward``)
    and freezes the observation statistics.

    Example:
        >>> from omegaconf import OmegaConf
        >>> normalization_transforms(OmegaConf.create({"normalize_observations": True}))
        [ObservationRunningNorm(keys=['observation'], clip=10.0, frozen=False)]
        >>> normalization_transforms(OmegaConf.create({}))
        []
    """
    from torchrl.envs import RewardScaling

    transforms: list[Transform] = []
    if cfg.get("normalize_observations", False):
        transforms.append(ObservationRunningNorm(clip=cfg.get("clip_observations", 10.0), frozen=evaluation))
    if evaluation:
        return transforms
    scale = cfg.get("reward_scale", 1.0)
    if scale is not None and float(scale) != 1.0:
        transforms.append(RewardScaling(loc=0.0, scale=float(scale)))
    if cfg.get("normalize_rewards", False):
        transforms.append(RewardRunningScale(gamma=cfg.get("reward_norm_gamma", 0.99), clip=cfg.get("clip_rewards", 10.0)))
    return transforms


def _norm_transforms(env: EnvBase) -> list[Transform]:
    found = []
    while isinstance(env, TransformedEnv):
        stack = [env.transform]
        while stack:
            t = stack.pop(0)
            if isinstance(t, Compose):
                stack = list(t.transforms) + stack
            elif isinstance(t, _NORM_TYPES):
                found.append(t)
        env = env.base_env
    return found


def normalization_state_dict(env: EnvBase) -> dict:
    """The running statistics of every normalisation transform of ``env`` (``{}`` if none), for a checkpoint.

    Keys are ``"<i>.<name>"`` (``i``: the transform's rank among the normalisation transforms).

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from pg_modules.envs.gym_vector import GymVectorEnv
        >>> env = TransformedEnv(GymVectorEnv("Pendulum-v1", 2), Compose(ObservationRunningNorm(), RewardRunningScale()))
        >>> sorted(normalization_state_dict(env))
        ['0.count', '0.mean', '0.var', '1.return_count', '1.return_mean', '1.return_var']
    """
    out = {}
    for i, t in enumerate(_norm_transforms(env)):
        for name, value in t.state_dict().items():
            out[f"{i}.{name}"] = value.clone()
    return out


def load_normalization_state_dict(env: EnvBase, state: dict) -> None:
    """Restores :func:`normalization_state_dict` into ``env`` (in place); raises ``KeyError`` on a mismatch.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from pg_modules.envs.gym_vector import GymVectorEnv
        >>> env = TransformedEnv(GymVectorEnv("Pendulum-v1", 2), ObservationRunningNorm())
        >>> state = normalization_state_dict(env)
        >>> state["0.count"] += 5
        >>> load_normalization_state_dict(env, state)
        >>> float(env.transform.count) > 5
        True
    """
    transforms = _norm_transforms(env)
    expected = {f"{i}.{name}" for i, t in enumerate(transforms) for name in t.state_dict()}
    if set(state) != expected:
        raise KeyError(
            f"normalisation state does not fit this env (changed normalize_* options?): "
            f"saved {sorted(state)}, env has {sorted(expected)}"
        )
    for i, t in enumerate(transforms):
        t.load_state_dict({name: state[f"{i}.{name}"] for name in t.state_dict()})


def share_normalization(eval_env: EnvBase, train_env: EnvBase) -> EnvBase:
    """Make ``eval_env``'s observation normalisation use ``train_env``'s statistics, frozen.

    The evaluation transform then holds the *same* tensors as the training one (updated in place
    by training), so it always normalises with the current training statistics and never changes
    them. Returns ``eval_env``.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from pg_modules.envs.gym_vector import GymVectorEnv
        >>> train = TransformedEnv(GymVectorEnv("Pendulum-v1", 2), ObservationRunningNorm())
        >>> evaluation = share_normalization(TransformedEnv(GymVectorEnv("Pendulum-v1", 3), ObservationRunningNorm()), train)
        >>> _ = train.rollout(10)
        >>> bool(torch.equal(evaluation.transform.mean, train.transform.mean)), evaluation.transform.frozen
        (True, True)
    """
    train = [t for t in _norm_transforms(train_env) if isinstance(t, ObservationRunningNorm)]
    evals = [t for t in _norm_transforms(eval_env) if isinstance(t, ObservationRunningNorm)]
    if len(train) != len(evals):
        raise ValueError(
            f"share_normalization: the training env has {len(train)} observation normalisation(s), "
            f"the evaluation env {len(evals)}"
        )
    for src, dst in zip(train, evals, strict=True):
        if src.mean.shape != dst.mean.shape:
            raise ValueError(f"share_normalization: statistics of shape {tuple(src.mean.shape)} vs {tuple(dst.mean.shape)}")
        # the same tensors (training updates them in place): always current, never written here
        dst.mean, dst.var, dst.count = src.mean, src.var, src.count
        dst.frozen = True
    return eval_env

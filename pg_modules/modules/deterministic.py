"""The deterministic actor of DPG / DDPG and its exploration noise.

* :func:`deterministic_actor`: ``mu(s)``, a TorchRL :class:`~torchrl.modules.Actor` whose
  network output is squashed into a ``Bounded`` action spec, ``loc + scale * tanh(x)``
  (:class:`TanhBounds`; an ``Unbounded`` spec is left as it is). DPG differentiates the critic
  through this action, so the squashing keeps the gradient alive at the bounds where clipping
  would zero it.
* :func:`exploration_noise`: ``"gaussian"`` (TorchRL's
  :class:`~torchrl.modules.AdditiveGaussianModule`: ``a + sigma * half_range * N(0, 1)``,
  clipped to the spec; CleanRL's and Stable-Baselines3's DDPG noise), ``"ou"`` (TorchRL's
  :class:`~torchrl.modules.OrnsteinUhlenbeckProcessModule`, the DDPG paper's temporally
  correlated noise, restarted at each episode start by :class:`EpisodeStart`), or ``"none"``;
  ``sigma`` is in units of the action half-range, annealed linearly to ``sigma_end`` over
  ``annealing_frames`` (the modules' ``step(frames)``).
* :func:`exploration_policy`: the actor followed by the noise, for a collector. The noise acts
  only under ``ExplorationType.RANDOM`` (a collector's default): evaluation under
  ``DETERMINISTIC`` runs ``mu(s)`` alone.

Uniform random actions for the first frames are the collector's ``init_random_frames``
(TorchRL's :class:`~torchrl.collectors.Collector` draws them from the env's action spec).

Example:
    >>> import torch
    >>> from torch import nn
    >>> from tensordict import TensorDict
    >>> from torchrl.data import Bounded
    >>> from torchrl.envs import ExplorationType, set_exploration_type
    >>> spec = Bounded(-2.0, 2.0, (1,))
    >>> actor = deterministic_actor(nn.Linear(3, 1), spec)
    >>> noise = exploration_noise("gaussian", spec, sigma=0.1)
    >>> policy = exploration_policy(actor, noise)
    >>> td = TensorDict({"observation": torch.randn(1000, 3)}, [1000])
    >>> with set_exploration_type(ExplorationType.RANDOM):
    ...     noisy = policy(td.clone())["action"]
    >>> with set_exploration_type(ExplorationType.DETERMINISTIC):
    ...     greedy = policy(td.clone())["action"]
    >>> bool(greedy.abs().max() < 2), round(float((noisy - greedy).detach().std()), 1)  # sigma 0.1 x half-range 2
    (True, 0.2)
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Bounded, TensorSpec, Unbounded
from torchrl.modules import Actor, AdditiveGaussianModule, OrnsteinUhlenbeckProcessModule

from pg_modules.modules.actors import unbatch_action_spec

__all__ = [
    "NOISES",
    "TanhBounds",
    "EpisodeStart",
    "deterministic_actor",
    "action_half_range",
    "exploration_noise",
    "exploration_policy",
    "GaussianExplorationSampler",
    "noisy_collection_policy",
]

#: ``algo.noise``: exploration noise added to ``mu(s)`` while collecting
NOISES = ("gaussian", "ou", "none")


class TanhBounds(nn.Module):
    """``loc + scale * tanh(x)``: any real ``x`` into ``[low, high]`` (``loc``, ``scale`` the
    centre and half-width of the bounds, buffers of the action's shape).

    Example:
        >>> TanhBounds(torch.tensor([-2.0]), torch.tensor([2.0]))(torch.tensor([[0.0], [100.0]]))
        tensor([[0.],
                [2.]])
    """

    loc: torch.Tensor  # buffers
    scale: torch.Tensor

    def __init__(self, low: torch.Tensor, high: torch.Tensor):
        super().__init__()
        low, high = torch.as_tensor(low, dtype=torch.float32), torch.as_tensor(high, dtype=torch.float32)
        self.register_buffer("loc", (high + low) / 2)
        self.register_buffer("scale", (high - low) / 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.addcmul(self.loc, self.scale, torch.tanh(x))


class EpisodeStart(TensorDictModuleBase):
    """Writes ``is_init`` (``step_count == 0``: the first step of an episode) for the
    Ornstein-Uhlenbeck noise, which restarts its process there (TorchRL's ``InitTracker``
    entry, from the ``step_count`` our envs keep).

    Example:
        >>> from tensordict import TensorDict
        >>> EpisodeStart()(TensorDict({"step_count": torch.tensor([[0], [3]])}, [2]))["is_init"].squeeze(-1)
        tensor([ True, False])
    """

    def __init__(self, step_count_key: NestedKey = "step_count", is_init_key: NestedKey = "is_init"):
        super().__init__()
        # tensordict annotates the setters list[str | tuple[str]], narrower than the NestedKey they take
        self.in_keys, self.out_keys = [step_count_key], [is_init_key]  # type: ignore[list-item]

    def forward(self, tensordict):
        step_count = tensordict.get(self.in_keys[0], None)
        if step_count is not None:
            tensordict.set(self.out_keys[0], step_count == 0)
        return tensordict


def _one_action_spec(spec: TensorSpec) -> TensorSpec:
    _, spec = unbatch_action_spec(spec)
    if not isinstance(spec, (Bounded, Unbounded)) or not spec.dtype.is_floating_point:
        raise ValueError(
            f"a deterministic actor needs a continuous (Bounded or Unbounded float) action spec, got {type(spec).__name__}"
        )
    return spec


def deterministic_actor(
    net: nn.Module,
    spec: TensorSpec,
    in_key: NestedKey = "observation",
    *,
    action_key: NestedKey = "action",
    squash: bool = True,
) -> Actor:
    """``mu(s)``: ``net`` (``action_dim`` outputs) then, for a ``Bounded`` spec and ``squash``,
    :class:`TanhBounds` into the bounds; a TorchRL :class:`~torchrl.modules.Actor` reading
    ``in_key`` and writing ``action_key``, deterministic under every exploration type (noise
    is :func:`exploration_noise`'s). ``spec``: one env's or a batched env's action spec.

    Example:
        >>> from tensordict import TensorDict
        >>> actor = deterministic_actor(nn.Linear(3, 2), Bounded(-1.0, 1.0, (4, 2)))  # 4 envs' spec
        >>> td = actor(TensorDict({"observation": 100 * torch.randn(4, 3)}, [4]))
        >>> td["action"].shape, bool(td["action"].abs().max() <= 1)
        (torch.Size([4, 2]), True)
    """
    spec = _one_action_spec(spec)
    module = nn.Sequential(net, TanhBounds(spec.space.low, spec.space.high)) if squash and isinstance(spec, Bounded) else net
    return Actor(module, in_keys=[in_key], out_keys=[action_key], spec=spec)


def action_half_range(spec: TensorSpec) -> torch.Tensor:
    """Half the width of a ``Bounded`` spec per action dim (ones for ``Unbounded``): the unit of
    the noise scales, so that ``sigma=0.1`` is 10% of the range on every env (SB3's and
    CleanRL's convention).

    Example:
        >>> action_half_range(Bounded(-2.0, 2.0, (1,)))
        tensor([2.])
    """
    spec = _one_action_spec(spec)
    if isinstance(spec, Bounded):
        return ((spec.space.high - spec.space.low) / 2).float()
    return torch.ones(spec.shape[-1:])


def exploration_noise(
    kind: str,
    spec: TensorSpec,
    *,
    sigma: float = 0.1,
    sigma_end: float | None = None,
    annealing_frames: int = 0,
    theta: float = 0.15,
    dt: float = 0.01,
    action_key: NestedKey = "action",
) -> AdditiveGaussianModule | _OUNoise | None:
    """The exploration noise module ``kind`` in :data:`NOISES` for actions of ``spec`` (``None``
    for ``"none"``).

    * ``"gaussian"``: :class:`~torchrl.modules.AdditiveGaussianModule`, ``a + s * h * N(0, 1)``
      clipped into the spec, ``h`` the half-range (:func:`action_half_range`), ``s`` from
      ``sigma`` to ``sigma_end`` linearly over ``annealing_frames`` calls' worth of
      ``step(frames)`` (``0``: constant);
    * ``"ou"``: :class:`EpisodeStart` then :class:`~torchrl.modules.OrnsteinUhlenbeckProcessModule`
      (``theta``, ``dt``, process scale ``sigma * h``), its output scaled by ``eps`` from 1 to
      ``sigma_end / sigma`` over ``annealing_frames``, clipped into the spec. The
      sequence's ``step(frames)`` anneals.

    Example:
        >>> noise = exploration_noise("gaussian", Bounded(-1.0, 1.0, (2,)), sigma=0.2, sigma_end=0.1, annealing_frames=10)
        >>> noise.step(5); round(float(noise.sigma), 2)
        0.15
    """
    if kind not in NOISES:
        raise ValueError(f"noise must be one of {NOISES}, got {kind!r}")
    if kind == "none":
        return None
    spec = _one_action_spec(spec)
    half = action_half_range(spec)
    sigma_end = sigma if sigma_end is None else sigma_end
    anneal = annealing_frames > 0 and sigma_end != sigma
    if kind == "gaussian":
        return AdditiveGaussianModule(
            spec,
            sigma_init=sigma,
            sigma_end=sigma_end if anneal else sigma,
            annealing_num_steps=annealing_frames if anneal else 1,
            std=half.tolist(),
            action_key=action_key,
        )
    ou = OrnsteinUhlenbeckProcessModule(
        spec,
        eps_init=1.0,
        eps_end=sigma_end / sigma if anneal and sigma > 0 else 1.0,
        annealing_num_steps=annealing_frames if anneal else 1,
        theta=theta,
        sigma=sigma * half,
        dt=dt,
        action_key=action_key,
        safe=True,
    )
    return _OUNoise(EpisodeStart(), ou)


class _OUNoise(TensorDictSequential):
    """:class:`EpisodeStart` then the Ornstein-Uhlenbeck module; ``step`` anneals the latter."""

    def step(self, frames: int = 1) -> None:
        ou = self.module[-1]
        assert isinstance(ou, OrnsteinUhlenbeckProcessModule)
        ou.step(frames)


def exploration_policy(actor: TensorDictModuleBase, noise: TensorDictModuleBase | None) -> TensorDictModuleBase:
    """The collection policy: ``actor`` then ``noise`` (the actor itself without noise)."""
    return actor if noise is None else TensorDictSequential(actor, noise)


class GaussianExplorationSampler(TensorDictModuleBase):
    """A lean stand-in for ``exploration_policy(actor, AdditiveGaussianModule)`` in a collector:
    the actor's network on the observation tensor, then the module's noise, the same draws
    (``torch.normal(mean, std) * sigma``, clamped into the spec as its ``spec.project`` does),
    without the two tensordict modules' dispatch and spec lookups (~0.3 -> ~0.1 ms per env step
    on one HalfCheetah env). The actor and the noise module stay the source of the parameters
    and of the annealed ``sigma``. Noise only under ``ExplorationType.RANDOM`` (or none set).

    Example:
        >>> from tensordict import TensorDict
        >>> spec = Bounded(-1.0, 1.0, (2,))
        >>> actor, noise = deterministic_actor(nn.Linear(3, 2), spec), exploration_noise("gaussian", spec)
        >>> td = TensorDict({"observation": torch.randn(4, 3)}, [4])
        >>> _ = torch.manual_seed(0); lean = GaussianExplorationSampler(actor, noise)(td.clone())["action"]
        >>> _ = torch.manual_seed(0); full = exploration_policy(actor, noise)(td.clone())["action"]
        >>> torch.equal(lean, full)
        True
    """

    def __init__(self, actor: Actor, noise: AdditiveGaussianModule):
        super().__init__()
        self.actor, self.noise = actor, noise
        self.in_keys, self.out_keys = list(actor.in_keys), list(actor.out_keys)
        spec = noise.spec[noise.action_key]
        self.__dict__["_bounds"] = (spec.space.low, spec.space.high) if isinstance(spec, Bounded) else None

    def forward(self, tensordict):
        from torchrl.envs.utils import ExplorationType, exploration_type

        action = self.actor.module(tensordict.get(self.in_keys[0]))
        mode = exploration_type()
        if mode is ExplorationType.RANDOM or mode is None:
            noise = self.noise
            shape = action.shape
            action = action + torch.normal(mean=noise.mean.expand(shape), std=noise.std.expand(shape)) * noise.sigma
            if self._bounds is not None:
                low, high = self._bounds
                action = torch.clamp(action, low.expand_as(action), high.expand_as(action))
        tensordict.set(self.out_keys[0], action)
        return tensordict


def noisy_collection_policy(actor: TensorDictModuleBase, noise: TensorDictModuleBase | None) -> TensorDictModuleBase:
    """The policy a collector should run: :class:`GaussianExplorationSampler` where it reproduces
    ``exploration_policy(actor, noise)`` exactly (a plain one-input :func:`deterministic_actor`
    and TorchRL's Gaussian module on float means and stds), else that policy itself."""
    lean = (
        isinstance(noise, AdditiveGaussianModule)
        and type(actor) is Actor
        and len(actor.in_keys) == 1
        and len(actor.out_keys) == 1
        and list(noise.out_keys) == list(actor.out_keys)
        and not (actor._forward_hooks or actor._forward_pre_hooks or noise._forward_hooks or noise._forward_pre_hooks)
        and not getattr(actor, "safe", False)
        and noise.mean.dtype.is_floating_point
        and noise.std.dtype.is_floating_point
    )
    return GaussianExplorationSampler(actor, noise) if lean else exploration_policy(actor, noise)

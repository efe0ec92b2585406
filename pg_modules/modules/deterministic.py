"""The deterministic actor of DPG / DDPG and its exploration noise.

:func:`deterministic_actor` is ``mu(s)``, squashed into a ``Bounded`` action spec by
:class:`TanhBounds`; :func:`exploration_noise` builds Gaussian or Ornstein-Uhlenbeck noise in
units of the action half-range; :func:`exploration_policy` chains the two for a collector. The
noise acts only under ``ExplorationType.RANDOM`` (a collector's default): evaluation under
``DETERMINISTIC`` runs ``mu(s)`` alone.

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

from pg_modules.modules.specs import unbatch_action_spec

__all__ = [
    "NOISES",
    "TanhBounds",
    "EpisodeStart",
    "deterministic_actor",
    "action_half_range",
    "exploration_noise",
    "exploration_policy",
]

#: ``algo.noise``: exploration noise added to ``mu(s)`` while collecting
NOISES = ("gaussian", "ou", "none")


class TanhBounds(nn.Module):
    """Squashes any real ``x`` into ``[low, high]``: ``loc + scale * tanh(x)``.

    Args:
        low (torch.Tensor): the lower bounds, of the action's shape.
        high (torch.Tensor): the upper bounds; ``loc`` and ``scale`` (buffers) are the centre and
            half-width of the bounds.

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
    """Writes ``is_init`` (``step_count == 0``: an episode's first step), TorchRL's ``InitTracker`` entry.

    The Ornstein-Uhlenbeck noise restarts its process there.

    Args:
        step_count_key (NestedKey, optional): the step counter read. Defaults to ``"step_count"``.
        is_init_key (NestedKey, optional): the flag written. Defaults to ``"is_init"``.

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
    """DPG's ``mu(s)``: ``net`` then, for a ``Bounded`` spec, :class:`TanhBounds` into the bounds.

    Deterministic under every exploration type (the noise is :func:`exploration_noise`'s).

    Args:
        net (nn.Module): the network, ``action_dim`` outputs.
        spec (TensorSpec): one env's or a batched env's ``Bounded`` / ``Unbounded`` float action spec.
        in_key (NestedKey, optional): the observation key. Defaults to ``"observation"``.
        action_key (NestedKey, optional): the action key. Defaults to ``"action"``.
        squash (bool, optional): squash into a ``Bounded`` spec's bounds. Defaults to ``True``.

    Returns:
        A TorchRL :class:`~torchrl.modules.Actor`.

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
    """Half the width of a ``Bounded`` spec per action dim (ones for ``Unbounded``), the unit of the noise scales.

    ``sigma=0.1`` is then 10% of the range on every env (SB3's and CleanRL's convention).

    Args:
        spec (TensorSpec): one env's or a batched env's continuous action spec.

    Returns:
        A float tensor ``[action_dim]``.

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
    """The exploration noise module of ``kind`` for actions of ``spec``.

    * ``"gaussian"``: :class:`~torchrl.modules.AdditiveGaussianModule`, ``a + s * h * N(0, 1)``
      clipped into the spec, ``h`` the half-range (:func:`action_half_range`), ``s`` annealed
      linearly from ``sigma`` to ``sigma_end`` by ``step(frames)``;
    * ``"ou"``: :class:`EpisodeStart` then :class:`~torchrl.modules.OrnsteinUhlenbeckProcessModule`
      (process scale ``sigma * h``), its output scaled by ``eps`` annealed from 1 to
      ``sigma_end / sigma``, clipped into the spec.

    Args:
        kind (str): one of :data:`NOISES`.
        spec (TensorSpec): one env's or a batched env's continuous action spec.
        sigma (float, optional): the noise scale, in action half-ranges. Defaults to ``0.1``.
        sigma_end (float, optional): the scale after annealing. Defaults to ``sigma``.
        annealing_frames (int, optional): frames of linear annealing; ``0``: constant. Defaults to ``0``.
        theta (float, optional): the OU mean reversion. Defaults to ``0.15``.
        dt (float, optional): the OU time step. Defaults to ``0.01``.
        action_key (NestedKey, optional): the action key. Defaults to ``"action"``.

    Returns:
        The noise module, ``None`` for ``"none"``.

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
    """The collection policy: ``actor`` then ``noise``.

    Args:
        actor (TensorDictModuleBase): the deterministic actor.
        noise (TensorDictModuleBase or None): its exploration noise (:func:`exploration_noise`).

    Returns:
        ``TensorDictSequential(actor, noise)``, or ``actor`` itself without noise.

    Example:
        >>> actor = deterministic_actor(nn.Linear(3, 1), Bounded(-1.0, 1.0, (1,)))
        >>> exploration_policy(actor, None) is actor
        True
    """
    return actor if noise is None else TensorDictSequential(actor, noise)

"""Pong from pixels, Karpathy style, as TorchRL components.

The environment of Andrej Karpathy's "Pong from Pixels" (2016) with TorchRL building blocks:
:class:`KarpathyPreprocess` (the post's ``prepro``: crop, 2x downsample, erase background,
binarise), :class:`FrameDifference` (``x = cur_x - prev_x``, zeros at every episode start),
:class:`ActionSubset` (``{0: DOWN, 1: UP}`` onto the ALE action ids) and :func:`make_pong_env`,
the three over :meth:`AleVectorEnv.raw <pg_modules.envs.ale.AleVectorEnv.raw>` (the frames of
``gymnasium.make("ALE/Pong-v5")`` from the native ALE vector env).

Example:
    >>> from pg_modules.envs.pong import make_pong_env
    >>> env = make_pong_env(num_envs=2, seed=0)
    >>> td = env.rollout(3)
    >>> td["observation"].shape, td["observation"].dtype
    (torch.Size([2, 3, 1, 80, 80]), torch.int8)
    >>> env.close()
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Categorical, Composite
from torchrl.envs import Compose, Transform, TransformedEnv
from torchrl.envs.transforms.utils import _get_reset

from pg_modules.envs.ale import AleVectorEnv

__all__ = [
    "ActionSubset",
    "FrameDifference",
    "KarpathyPreprocess",
    "PONG_FRAME_SHAPE",
    "make_pong_env",
]

#: Shape of a raw ALE Pong frame (height, width, RGB).
PONG_FRAME_SHAPE = (210, 160, 3)


def _mask_like(mask: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Reshapes a batch mask ``[*B]`` so that it broadcasts against ``x`` ``[*B, ...]``."""
    return mask.reshape(*mask.shape, *([1] * (x.ndim - mask.ndim)))


class KarpathyPreprocess(Transform):
    """Karpathy's ``prepro`` on raw Atari Pong frames.

    Equivalent to the numpy code of the blog post, applied to each frame of a
    batch::

        I = I[35:195]            # crop
        I = I[::2, ::2, 0]       # downsample by 2, keep the red channel
        I[I == 144] = 0          # erase background (type 1)
        I[I == 109] = 0          # erase background (type 2)
        I[I != 0] = 1            # paddles and ball -> 1

    Input: uint8 frames of shape ``[*B, 210, 160, 3]`` (or ``[*B, S, 210, 160, 3]``
    with ``stacked=True``). Output: ``dtype`` (float32 by default) frames of shape ``[*B, 1, 80, 80]``
    (resp. ``[*B, S, 80, 80]``), channel-first so a CNN can consume them directly;
    an MLP can flatten the last three dims. Values are exactly 0.0 or 1.0.

    The observation spec of ``out_keys`` is updated to
    ``Bounded(0, 1, shape=[*B, C, 80, 80], dtype=dtype)``.

    Args:
        in_keys (sequence of NestedKey, optional): keys holding the raw frames.
            Defaults to the pixel key of the env: ``"observation"`` (the key of
            the frames of :class:`~pg_modules.envs.ale.AleVectorEnv`, as in
            :func:`make_pong_env`), or ``"pixels"`` if the env has no
            ``"observation"`` but a ``"pixels"`` entry (e.g.
            ``GymEnv("ALE/Pong-v5")``; the raw ``"pixels"`` then stay in the
            output, exclude them if needed).
        out_keys (sequence of NestedKey, optional): where the preprocessed frames
            are written. Defaults to ``["observation"]`` (in-place replacement,
            so the raw pixels do not appear in the output).
        stacked (bool, optional): if ``True``, the raw frames carry an extra
            frame-stack dimension right before ``(210, 160, 3)`` (as
            :class:`ale_py.vector_env.AtariVectorEnv` does, with ``stack_num=1``);
            that dimension becomes the channel dimension of the output instead of
            adding a new singleton one. Defaults to ``False``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> frames = torch.randint(0, 256, (4, 210, 160, 3), dtype=torch.uint8)
        >>> out = KarpathyPreprocess()(TensorDict(observation=frames, batch_size=[4]))
        >>> out["observation"].shape, out["observation"].dtype
        (torch.Size([4, 1, 80, 80]), torch.float32)
    """

    CROP = (35, 195)
    STRIDE = 2
    BACKGROUND = (144, 109)

    def __init__(
        self,
        in_keys: Sequence | None = None,
        out_keys: Sequence | None = None,
        *,
        stacked: bool = False,
        dtype: torch.dtype = torch.float32,
    ):
        self._auto_in_key = in_keys is None
        if in_keys is None:
            in_keys = ["observation"]
        if out_keys is None:
            out_keys = ["observation"]
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))
        self.stacked = stacked
        self.dtype = dtype
        # lookup table: pixel value (red channel) -> 0 (background/black) or 1
        lut = torch.ones(256, dtype=dtype)
        lut[[0, *self.BACKGROUND]] = 0.0
        self.register_buffer("_lut", lut, persistent=False)
        # frames on the CPU: numpy's take indexes with the uint8 pixels themselves (no int64 copy)
        self._numpy_lut = lut.numpy() if dtype != torch.bfloat16 else None

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        if tuple(obs.shape[-3:]) != PONG_FRAME_SHAPE:
            raise ValueError(f"{type(self).__name__} expects frames of shape [..., 210, 160, 3], got {tuple(obs.shape)}.")
        lo, hi = self.CROP
        s = self.STRIDE
        x = obs[..., lo:hi:s, ::s, 0]
        if self._numpy_lut is not None and x.device.type == "cpu" and x.dtype == torch.uint8:
            out = torch.from_numpy(self._numpy_lut.take(x.numpy()))
        else:
            out = torch.take(self._lut.to(x.device), x.long())
        if not self.stacked:
            out = out.unsqueeze(-3)
        return out

    def _resolve_in_key(self, keys) -> None:
        if self._auto_in_key:
            if "observation" not in keys and "pixels" in keys:
                # e.g. GymEnv("ALE/Pong-v5") calls its frames "pixels"
                self.in_keys = ["pixels"]
            self._auto_in_key = False

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self._auto_in_key:
            self._resolve_in_key(next_tensordict.keys())
        return super()._call(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def _out_shape(self, in_shape: torch.Size) -> torch.Size:
        if tuple(in_shape[-3:]) != PONG_FRAME_SHAPE:
            raise ValueError(f"{type(self).__name__} expects a spec of shape [..., 210, 160, 3], got {tuple(in_shape)}.")
        h = len(range(self.CROP[0], self.CROP[1], self.STRIDE))
        w = len(range(0, PONG_FRAME_SHAPE[1], self.STRIDE))
        if self.stacked:
            return torch.Size([*in_shape[:-3], h, w])
        return torch.Size([*in_shape[:-3], 1, h, w])

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self._auto_in_key:
            self._resolve_in_key(observation_spec.keys())
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            in_spec = observation_spec[in_key]
            observation_spec[out_key] = Bounded(
                low=0.0,
                high=1.0,
                shape=self._out_shape(in_spec.shape),
                dtype=self.dtype,
                device=in_spec.device,
            )
        return observation_spec


class FrameDifference(Transform):
    """Replaces an observation ``x_t`` by the difference ``x_t - x_{t-1}``.

    As in Karpathy's ``prev_x = None`` at episode start, the difference is all
    zeros at the first observation of every episode. The transform is batched and
    keeps one previous frame per sub-environment, so partial resets (the
    ``"_reset"`` mask of TorchRL, including the auto-resets of a vector env that
    :class:`~pg_modules.envs.ale.AleVectorEnv` or :class:`~torchrl.envs.GymWrapper`
    turn into masked resets) only zero the
    sub-environments that actually start a new episode.

    At a step where an episode ends, ``("next", out_key)`` is the difference
    between the final frame the env reports and the one before it; the
    following root observation of that sub-env (the reset observation) is
    zeros. (The native ALE vector env reports the previous frame as final
    frame, making that difference zero; see :func:`make_pong_env`.)

    The transform is stateful (it stores the last frame and the last output per
    sub-env) and assumes that the env is used sequentially, as in
    :meth:`~torchrl.envs.EnvBase.rollout` or a data collector: every ``step`` of
    the env follows the previous ``step`` or ``reset`` of the same env.

    Args:
        in_keys (sequence of NestedKey, optional): key of the (preprocessed)
            frame. Defaults to ``["observation"]``.
        out_keys (sequence of NestedKey, optional): where the difference is
            written. Defaults to ``in_keys`` (in-place replacement).

    The output spec is ``Bounded(-1, 1)`` with the input's shape and dtype (this
    bound holds for binary frames such as those of :class:`KarpathyPreprocess`).

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from pg_modules.envs.ale import AleVectorEnv
        >>> env = TransformedEnv(
        ...     AleVectorEnv.raw("Pong", 2, seed=0),
        ...     Compose(KarpathyPreprocess(stacked=True), FrameDifference()),
        ...     auto_unwrap=True,
        ... )
        >>> td = env.reset()
        >>> bool((td["observation"] == 0).all())  # zeros at episode start
        True
        >>> env.close()
    """

    def __init__(
        self,
        in_keys: Sequence | None = None,
        out_keys: Sequence | None = None,
    ):
        if in_keys is None:
            in_keys = ["observation"]
        if out_keys is None:
            out_keys = list(in_keys)
        if len(in_keys) != 1 or len(out_keys) != 1:
            raise ValueError("FrameDifference supports exactly one in_key/out_key.")
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))
        self._prev: torch.Tensor | None = None
        self._last: torch.Tensor | None = None

    @property
    def _reset_key(self):
        parent = self.parent
        if parent is not None:
            reset_keys = parent.reset_keys
            if reset_keys:
                return reset_keys[0]
        return "_reset"

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        x = next_tensordict.get(self.in_keys[0])
        if self._prev is None or self._prev.shape != x.shape:
            # stepping without a reset: treat as an episode start
            diff = torch.zeros_like(x)
            self._prev = x.clone()
        else:
            diff = x - self._prev
            self._prev.copy_(x)
        self._last = diff.clone()
        next_tensordict.set(self.out_keys[0], diff)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        x = tensordict_reset.get(self.in_keys[0])
        if tensordict is None:
            reset = None
        else:
            reset = _get_reset(self._reset_key, tensordict)
        if reset is None or bool(reset.all()) or self._prev is None or self._prev.shape != x.shape:
            self._prev = x.clone()
            self._last = torch.zeros_like(x)
            tensordict_reset.set(self.out_keys[0], self._last.clone())
            return tensordict_reset
        mask = _mask_like(reset.to(x.device), x)
        assert self._last is not None  # set with _prev
        self._prev = torch.where(mask, x, self._prev)
        self._last = torch.where(mask, torch.zeros((), dtype=x.dtype), self._last)
        tensordict_reset.set(self.out_keys[0], self._last.clone())
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError("FrameDifference is stateful and only works inside a TransformedEnv.")

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        in_spec = observation_spec[self.in_keys[0]]
        observation_spec[self.out_keys[0]] = Bounded(
            low=-1.0,
            high=1.0,
            shape=in_spec.shape,
            dtype=in_spec.dtype,
            device=in_spec.device,
        )
        return observation_spec


class ActionSubset(Transform):
    """Exposes a subset of a discrete action space as ``Categorical(len(action_subset))``.

    The policy writes an integer index ``i`` in ``[0, len(action_subset))``; the
    base env receives ``action_subset[i]``. The tensordict seen by the policy and
    the collector keeps the index (TorchRL applies the inverse transform to a
    copy that is handed to the base env).

    With the default ``(3, 2)`` on Pong (ALE minimal action set ``NOOP, FIRE,
    RIGHT, LEFT, RIGHTFIRE, LEFTFIRE``), index 0 -> 3 (LEFT = paddle DOWN) and
    index 1 -> 2 (RIGHT = paddle UP), so a Bernoulli head's sample 1 means UP,
    as in Karpathy's ``action = 2 if np.random.uniform() < aprob else 3``.

    Args:
        action_subset (sequence of int, optional): the base-env action ids, in
            the order of the exposed indices. Defaults to ``(3, 2)``.
        action_key (NestedKey, optional): the action key. Defaults to ``"action"``.

    The base env's action spec must be :class:`~torchrl.data.Categorical`
    (integer encoding, e.g. ``GymWrapper(..., categorical_action_encoding=True)``).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> t = ActionSubset((3, 2))
        >>> t.inv(TensorDict(action=torch.tensor([0, 1, 1]), batch_size=[3]))["action"]
        tensor([3, 2, 2])
    """

    def __init__(self, action_subset: Sequence[int] = (3, 2), action_key="action"):
        action_subset = tuple(int(a) for a in action_subset)
        if len(action_subset) == 0:
            raise ValueError("action_subset must not be empty.")
        super().__init__(
            in_keys=[],
            out_keys=[],
            in_keys_inv=[action_key],
            out_keys_inv=[action_key],
        )
        self.action_subset = action_subset
        self.register_buffer("_table", torch.as_tensor(action_subset, dtype=torch.long))

    def _inv_apply_transform(self, action: torch.Tensor) -> torch.Tensor:
        table = self._table
        if table.device != action.device:
            table = table.to(action.device)
        return table[action.long()]

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        input_spec = input_spec.clone()
        key = ("full_action_spec", self.in_keys_inv[0])
        spec = input_spec[key]
        if not isinstance(spec, Categorical):
            raise TypeError(f"{type(self).__name__} needs a Categorical base action spec, got {type(spec)}.")
        n = int(spec.space.n)
        if any(a < 0 or a >= n for a in self.action_subset):
            raise ValueError(f"action_subset={self.action_subset} out of range for {n} base actions.")
        input_spec[key] = Categorical(
            len(self.action_subset),
            shape=spec.shape,
            device=spec.device,
            dtype=spec.dtype,
        )
        return input_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(action_subset={self.action_subset})"


def make_pong_env(
    *,
    env_id: str = "ALE/Pong-v5",
    num_envs: int = 16,
    seed: int | None = 0,
    frameskip: int = 4,
    repeat_action_probability: float = 0.25,
    action_subset: Sequence[int] = (3, 2),
    max_episode_frames: int = 108_000,
    num_threads: int = 0,
    observation_dtype: torch.dtype = torch.int8,
    device: torch.device | str | None = "cpu",
) -> TransformedEnv:
    """Batched Karpathy-style Pong-from-pixels env (TorchRL).

    The frames of ``gymnasium.make(env_id)`` (``ALE/Pong-v5``: frameskip 4, sticky actions 0.25,
    108k-frame limit, raw RGB; no noop/fire reset, no reward clipping) from the native ALE vector
    env in :meth:`AleVectorEnv.raw <pg_modules.envs.ale.AleVectorEnv.raw>` (which computes
    ``"episode_reward"`` and ``"step_count"``), then :class:`KarpathyPreprocess`,
    :class:`FrameDifference` and :class:`ActionSubset`. At the step where an episode ends the
    native env returns the previous frame (it does not render the final one), so ``("next",
    "observation")`` there is an all-zero difference; policies never act on it.

    Output keys (``B = num_envs``): ``"observation"`` ``observation_dtype`` ``[B, 1, 80, 80]``
    (values in {-1, 0, 1}), ``"action"`` int64 ``[B]``, ``("next", "reward")`` float32 ``[B, 1]``
    (+1/-1 when a point is scored), ``"done"``, ``"terminated"``, ``"truncated"`` bool ``[B, 1]``,
    ``"episode_reward"`` float32 ``[B, 1]``, ``"step_count"`` int64 ``[B, 1]``.

    Args:
        env_id (str): ALE environment id, ``"ALE/<Game>-v5"`` style; only the game name is used.
            Defaults to ``"ALE/Pong-v5"``.
        num_envs (int): number of sub-environments (the env batch size). Defaults to 16.
        seed (int or None): sub-env ``i`` is seeded with ``seed + i``; the same seed and actions
            give identical rollouts. ``None`` leaves the envs unseeded. Defaults to 0.
        frameskip (int): emulator frames per agent step. Defaults to 4.
        repeat_action_probability (float): sticky-action probability, per emulator frame. Defaults to 0.25.
        action_subset (sequence of int): ALE action ids exposed to the agent, in index order.
            Defaults to ``(3, 2)``: 0 = DOWN, 1 = UP.
        max_episode_frames (int): episode truncation limit, in emulator frames (set episode limits
            here: the native env decides when an episode ends). Defaults to 108000.
        num_threads (int): worker threads of the ALE vector env; 0: one per usable core, at most
            ``num_envs``. Defaults to 0.
        observation_dtype (torch.dtype): dtype of the difference frames. Defaults to ``torch.int8``
            (networks cast to float on input).
        device (torch.device or str): device of the output tensors. Defaults to ``"cpu"``.

    Returns:
        A :class:`~torchrl.envs.TransformedEnv` with ``batch_size=[num_envs]``. The frame
        difference keeps state (:class:`FrameDifference`): use the env sequentially (``rollout``,
        collectors); an explicit ``reset()`` restarts every sub-env.

    Example:
        >>> import torch
        >>> env = make_pong_env(num_envs=4, seed=0)
        >>> env.action_spec
        Categorical(
            shape=torch.Size([4]),
            space=CategoricalBox(n=2),
            device=cpu,
            dtype=torch.int64,
            domain=discrete)
        >>> td = env.rollout(5)
        >>> td["observation"].shape, td["next", "reward"].shape
        (torch.Size([4, 5, 1, 80, 80]), torch.Size([4, 5, 1]))
        >>> env.close()
    """
    base = AleVectorEnv.raw(
        env_id,
        num_envs,
        frameskip=frameskip,
        repeat_action_probability=repeat_action_probability,
        max_episode_frames=max_episode_frames,
        num_threads=num_threads,
        game_over_entry=False,
        seed=seed,
        device=device,
    )
    transforms = Compose(
        KarpathyPreprocess(stacked=True, dtype=observation_dtype), FrameDifference(), ActionSubset(action_subset)
    )
    return TransformedEnv(base, transforms, auto_unwrap=True)

"""A lean TorchRL env over a gymnasium vector env, with episode statistics built in.

:class:`GymVectorEnv` steps a gymnasium vector env directly (no :class:`~torchrl.envs.GymWrapper`,
no transforms on the hot path): its specs are built once from the gymnasium spaces, numpy
outputs become tensors with :func:`torch.from_numpy` (float64 observations and rewards are cast
to float32), and it computes ``episode_reward`` (like :class:`~torchrl.envs.RewardSum`) and
``step_count`` (like :class:`~torchrl.envs.StepCounter`) itself.

Resets follow TorchRL's contract rather than gymnasium's autoreset: the vector env runs with
autoreset *disabled*, so a done step returns the true final observation in
``("next", "observation")``, and TorchRL's partial reset (``reset`` with a ``"_reset"`` mask,
which :meth:`~torchrl.envs.EnvBase.step_and_maybe_reset` and the collectors issue) resets exactly
the sub-envs of the mask (``vector_env.reset(options={"reset_mask": mask})``). The root
observation of the following step is then the reset one. Gymnasium's numpy ``CartPoleVectorEnv``
(the ``vector_entry_point`` of CartPole-v0/v1) only autoresets at the next step; it runs behind
:class:`CartPoleMaskedReset`, which gives it the same masked reset (the same random draws as its
own autoreset, without the extra no-op step).

Entries (batch size ``[num_envs]``)::

    observation              float32 (float64 observation spaces are cast)
    action                   int64 Categorical (Discrete) | float32 Bounded (Box)
    ("next", "reward")       [N, 1] float32
    done/terminated/truncated [N, 1] bool (root and "next")
    episode_reward           [N, 1] float32: the return so far (0 at a reset), root and "next"
    step_count               [N, 1] int64: steps so far (0 at a reset), root and "next"

:meth:`GymVectorEnv.step_and_maybe_reset` (what :class:`~torchrl.collectors.Collector` calls) is a
fused version of TorchRL's step + ``step_mdp`` + partial reset with the same output; inside a
:class:`~torchrl.envs.TransformedEnv` TorchRL's generic path runs over the same ``_step`` /
``_reset``. The ``info`` dicts of the vector env are not read (``GymWrapper`` turns some of them
into extra observation entries, e.g. MuJoCo's ``x_velocity``). ``rollout(...,
break_when_all_done=True)`` (evaluation) works: its ``"_step"`` mask may leave out sub-envs whose
episode ended (they are restarted behind the scenes and their entries are kept as they were).

Speed: with ``device=None`` the env is device-less, and a :class:`~torchrl.collectors.Collector`
built without devices then skips its per-step cast of every frame to a storing device (see
``benchmarks/env_step_rate.py``).

Example:
    >>> env = GymVectorEnv("CartPole-v1", num_envs=2)
    >>> _ = env.set_seed(0)
    >>> td = env.rollout(30, break_when_any_done=False)
    >>> td["observation"].shape, td["action"].dtype, td["next", "reward"].shape
    (torch.Size([2, 30, 4]), torch.int64, torch.Size([2, 30, 1]))
    >>> bool(((td["next", "episode_reward"] == td["next", "step_count"]).all()))  # CartPole: reward 1 per step
    True
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from pg_modules.envs.lean import LeanVectorEnv

__all__ = ["CartPoleMaskedReset", "GymVectorEnv", "VECTORIZATIONS", "make_vector_env"]

#: ``vectorization`` values of :func:`make_vector_env` / :class:`GymVectorEnv`
VECTORIZATIONS = ("auto", "vector_entry_point", "sync")

_DISABLED = gym.vector.AutoresetMode.DISABLED
_INT64_MAX = torch.iinfo(torch.int64).max
#: root entries that step_mdp does not carry over to the next step's root (the env writes its own)
_NOT_CARRIED = frozenset(("next", "done", "terminated", "truncated", "reward", "_reset"))


class CartPoleMaskedReset(gym.vector.VectorWrapper):
    """Gymnasium's numpy ``CartPoleVectorEnv`` with autoreset disabled and masked resets.

    ``CartPoleVectorEnv`` only supports next-step autoreset: the step after a done one ignores
    the actions of the finished sub-envs and returns their reset observation with reward 0.
    This wrapper instead leaves finished sub-envs alone and resets them on
    ``reset(options={"reset_mask": mask})``, drawing their initial states exactly as the
    autoreset would (``np_random.uniform(low, high, size=(4, mask.sum()))``), so its episodes are
    those of the plain vector env with the no-op autoreset steps removed.

    Example:
        >>> venv = CartPoleMaskedReset(gym.make_vec("CartPole-v1", 3, vectorization_mode="vector_entry_point"))
        >>> obs, _ = venv.reset(seed=0)
        >>> obs2, _ = venv.reset(options={"reset_mask": np.array([True, False, False])})
        >>> bool((obs2[1:] == obs[1:]).all()), bool((obs2[0] != obs[0]).any())
        (True, True)
    """

    def __init__(self, env: gym.vector.VectorEnv):
        from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

        if not isinstance(env.unwrapped, CartPoleVectorEnv):
            raise TypeError(f"CartPoleMaskedReset wraps gymnasium's CartPoleVectorEnv, got {env.unwrapped}")
        super().__init__(env)
        self.metadata = {**env.metadata, "autoreset_mode": _DISABLED}
        self._cartpole = env.unwrapped

    def step(self, actions):
        if self.env is not self._cartpole:  # wrappers in between: they step it
            out = self.env.step(actions)
            # no autoreset at the next step: TorchRL resets the finished sub-envs through reset()
            self._cartpole.prev_done[:] = False
            return out
        return self._step_cartpole(actions)

    def _step_cartpole(self, actions):
        """``CartPoleVectorEnv.step`` (gymnasium 1.x) without its autoreset block, which has nothing
        to reset here, and with a cheaper action check than its ``MultiDiscrete.contains``: the
        same float64 operations in the same order, so the same states and outputs bit for bit.
        Up to :data:`SCALAR_PHYSICS_MAX_ENVS` sub-envs the arithmetic runs on Python floats, one
        sub-env at a time (numpy's per-call cost dominates arrays that small), the cosines and
        sines still by numpy, as the vector env computes them."""
        cp = self._cartpole
        actions = np.asarray(actions)
        if actions.shape != (cp.num_envs,) or actions.dtype.kind not in "iub":
            raise _bad_cartpole_actions(actions, cp.num_envs)
        assert cp.state is not None, "Call reset before using step method."
        scalar = cp.num_envs <= SCALAR_PHYSICS_MAX_ENVS and cp.state.dtype == np.float64  # Python floats are float64
        physics = _cartpole_physics_scalar if scalar else _cartpole_physics_numpy
        cp.state, terminated = physics(cp, actions)
        cp.steps += 1
        truncated = cp.steps >= cp.max_episode_steps
        if cp._sutton_barto_reward:
            reward = -np.array(terminated, dtype=np.float32)
        else:
            reward = np.ones_like(terminated, dtype=np.float32)
        return np.ascontiguousarray(cp.state.T, dtype=np.float32), reward, terminated, truncated, {}

    def reset(self, *, seed=None, options=None):
        if options is None or "reset_mask" not in options:
            return self.env.reset(seed=seed, options=options)
        options = dict(options)
        mask = options.pop("reset_mask")
        if seed is not None or options:
            raise ValueError("CartPoleMaskedReset: a masked reset takes no seed and no other options")
        mask = np.asarray(mask, dtype=np.bool_)
        if mask.shape != (self.num_envs,) or not mask.any():
            raise ValueError(f"reset_mask must be a bool array of shape ({self.num_envs},) with a True, got {mask}")
        cp = self._cartpole
        cp.state[:, mask] = cp.np_random.uniform(low=cp.low, high=cp.high, size=(4, int(mask.sum())))
        cp.steps[mask] = 0
        cp.prev_done[:] = False
        return cp.state.T.astype(np.float32), {}


#: up to this many sub-envs :meth:`CartPoleMaskedReset.step` runs the physics on Python floats
#: (``benchmarks/env_step_rate.py``'s "CartPole physics" rows: at 8 envs about a third of numpy's time)
SCALAR_PHYSICS_MAX_ENVS = 16


def _bad_cartpole_actions(actions: np.ndarray, num_envs: int) -> ValueError:
    return ValueError(f"CartPole actions must be {num_envs} integers in {{0, 1}}, got {actions!r}")


def _cartpole_physics_numpy(cp, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``CartPoleVectorEnv.step``'s physics on its ``[4, N]`` state: ``(new state, terminated)``."""
    if not ((actions == 0) | (actions == 1)).all():
        raise _bad_cartpole_actions(actions, len(actions))
    x, x_dot, theta, theta_dot = cp.state
    force = np.sign(actions - 0.5) * cp.force_mag
    costheta = np.cos(theta)
    sintheta = np.sin(theta)
    temp = (force + cp.polemass_length * np.square(theta_dot) * sintheta) / cp.total_mass
    thetaacc = (cp.gravity * sintheta - costheta * temp) / (
        cp.length * (4.0 / 3.0 - cp.masspole * np.square(costheta) / cp.total_mass)
    )
    xacc = temp - cp.polemass_length * thetaacc * costheta / cp.total_mass
    if cp.kinematics_integrator == "euler":
        x = x + cp.tau * x_dot
        x_dot = x_dot + cp.tau * xacc
        theta = theta + cp.tau * theta_dot
        theta_dot = theta_dot + cp.tau * thetaacc
    else:  # semi-implicit euler
        x_dot = x_dot + cp.tau * xacc
        x = x + cp.tau * x_dot
        theta_dot = theta_dot + cp.tau * thetaacc
        theta = theta + cp.tau * theta_dot
    terminated = (
        (x < -cp.x_threshold)
        | (x > cp.x_threshold)
        | (theta < -cp.theta_threshold_radians)
        | (theta > cp.theta_threshold_radians)
    )
    return np.stack((x, x_dot, theta, theta_dot)), terminated


def _cartpole_physics_scalar(cp, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_cartpole_physics_numpy` on Python floats, sub-env by sub-env: the same IEEE
    float64 operations in the same order (``np.square(v)`` is ``v * v``), so the same bits."""
    force_mag, polemass_length, total_mass = cp.force_mag, cp.polemass_length, cp.total_mass
    gravity, length, masspole, tau = cp.gravity, cp.length, cp.masspole, cp.tau
    x_limit, theta_limit = cp.x_threshold, cp.theta_threshold_radians
    euler = cp.kinematics_integrator == "euler"
    columns = cp.state.tolist()
    xs, x_dots, thetas, theta_dots = columns
    costhetas, sinthetas = np.cos(cp.state[2]).tolist(), np.sin(cp.state[2]).tolist()
    terminated = []
    for i, action in enumerate(actions.tolist()):
        if action == 1:
            force = force_mag
        elif action == 0:
            force = -force_mag
        else:
            raise _bad_cartpole_actions(actions, len(actions))
        x, x_dot, theta, theta_dot = xs[i], x_dots[i], thetas[i], theta_dots[i]
        costheta, sintheta = costhetas[i], sinthetas[i]
        temp = (force + polemass_length * (theta_dot * theta_dot) * sintheta) / total_mass
        thetaacc = (gravity * sintheta - costheta * temp) / (length * (4.0 / 3.0 - masspole * (costheta * costheta) / total_mass))
        xacc = temp - polemass_length * thetaacc * costheta / total_mass
        if euler:
            x, x_dot, theta, theta_dot = x + tau * x_dot, x_dot + tau * xacc, theta + tau * theta_dot, theta_dot + tau * thetaacc
        else:  # semi-implicit euler
            x_dot = x_dot + tau * xacc
            x = x + tau * x_dot
            theta_dot = theta_dot + tau * thetaacc
            theta = theta + tau * theta_dot
        xs[i], x_dots[i], thetas[i], theta_dots[i] = x, x_dot, theta, theta_dot
        terminated.append(x < -x_limit or x > x_limit or theta < -theta_limit or theta > theta_limit)
    return np.array(columns), np.array(terminated, dtype=np.bool_)


def _has_numpy_vector_entry_point(env_id: str) -> bool:
    spec = gym.spec(env_id)
    entry = spec.vector_entry_point
    return isinstance(entry, str) and entry.endswith(":CartPoleVectorEnv") and "classic_control" in entry


def make_vector_env(
    env_id: str,
    num_envs: int,
    *,
    max_episode_steps: int | None = None,
    vectorization: str = "auto",
    **env_kwargs,
) -> gym.vector.VectorEnv:
    """A gymnasium vector env with autoreset disabled and ``reset_mask`` resets.

    ``vectorization``: ``"vector_entry_point"`` (gymnasium's numpy-vectorised implementation;
    CartPole-v0/v1, behind :class:`CartPoleMaskedReset`), ``"sync"`` (``num_envs`` copies of
    ``gym.make(env_id)`` in a ``SyncVectorEnv``), or ``"auto"`` (the former where it exists).
    ``max_episode_steps`` ``None`` keeps the registered time limit.

    Example:
        >>> type(make_vector_env("CartPole-v1", 2)).__name__, type(make_vector_env("Pendulum-v1", 2)).__name__
        ('CartPoleMaskedReset', 'SyncVectorEnv')
    """
    if vectorization not in VECTORIZATIONS:
        raise ValueError(f"vectorization must be one of {VECTORIZATIONS}, got {vectorization!r}")
    if vectorization == "auto":
        vectorization = "vector_entry_point" if _has_numpy_vector_entry_point(env_id) else "sync"
    kwargs = dict(env_kwargs)
    if max_episode_steps is not None:
        kwargs["max_episode_steps"] = max_episode_steps
    if vectorization == "vector_entry_point":
        if not _has_numpy_vector_entry_point(env_id):
            raise ValueError(f"{env_id} has no numpy vector_entry_point this env supports: use vectorization='sync'")
        return CartPoleMaskedReset(gym.make_vec(env_id, num_envs, vectorization_mode="vector_entry_point", **kwargs))

    def make():
        return gym.make(env_id, **kwargs)

    return gym.vector.SyncVectorEnv([make] * num_envs, autoreset_mode=_DISABLED)


def _space_spec(space: gym.Space, shape, *, what: str):
    """A TorchRL spec of batch ``shape`` for a single-env gymnasium space (float64 -> float32)."""
    if isinstance(space, gym.spaces.Discrete):
        if int(space.start) != 0:
            raise NotImplementedError(f"{what}: Discrete spaces with start != 0 are not supported")
        return Categorical(int(space.n), shape=torch.Size(shape), dtype=torch.int64)
    if isinstance(space, gym.spaces.Box):
        dtype = (
            torch.float32
            if space.dtype in (np.float64, np.float32, np.float16)
            else torch.from_numpy(np.zeros((), space.dtype)).dtype
        )
        full = torch.Size([*shape, *space.shape])
        low = torch.as_tensor(np.asarray(space.low), dtype=dtype).expand(full).clone()
        high = torch.as_tensor(np.asarray(space.high), dtype=dtype).expand(full).clone()
        if dtype.is_floating_point and bool(low.isinf().all()) and bool(high.isinf().all()):
            return Unbounded(shape=full, dtype=dtype)  # as GymWrapper (MuJoCo observations)
        return Bounded(low=low, high=high, shape=full, dtype=dtype)
    raise NotImplementedError(
        f"{what}: gymnasium space {space} is not supported by GymVectorEnv (Box and Discrete are); use env.backend=gym_wrapper"
    )


class GymVectorEnv(LeanVectorEnv):
    """A gymnasium vector env as a batched TorchRL env, with ``episode_reward`` and ``step_count``.

    Args:
        env_id: a gymnasium id (built with :func:`make_vector_env`), or ``None`` with ``vector_env``.
        num_envs: number of sub-envs (ignored with ``vector_env``).

    Keyword Args:
        vector_env: a ready gymnasium vector env whose ``metadata["autoreset_mode"]`` is
            ``AutoresetMode.DISABLED`` and whose ``reset`` honours ``options={"reset_mask": ...}``
            (what :func:`make_vector_env` returns).
        max_episode_steps: time limit (``None``: the registered one).
        vectorization: see :func:`make_vector_env`.
        device: device of the output tensors (stepping is on the CPU); ``None``: a device-less
            env (CPU tensors), which lets a collector skip its per-step device casts.
        **env_kwargs: passed to ``gym.make`` / ``gym.make_vec``.

    The batch size is ``[num_envs]``. Seeding (:meth:`set_seed`) resets the vector env with that
    seed (``SyncVectorEnv`` seeds its sub-envs ``seed, seed + 1, ...``), as ``GymWrapper`` does;
    later resets draw from the seeded generators, so runs repeat exactly.

    Example:
        >>> env = GymVectorEnv("Pendulum-v1", num_envs=3)
        >>> env.action_spec.shape, env.observation_spec["observation"].dtype
        (torch.Size([3, 1]), torch.float32)
        >>> _ = env.set_seed(1)
        >>> td = env.rollout(200, break_when_any_done=False)  # Pendulum truncates at 200 steps
        >>> td["next", "truncated"][:, -1].all().item(), td["next", "step_count"][:, -1].squeeze(-1).tolist()
        (True, [200, 200, 200])
    """

    def __init__(
        self,
        env_id: str | None = None,
        num_envs: int = 1,
        *,
        vector_env: gym.vector.VectorEnv | None = None,
        max_episode_steps: int | None = None,
        vectorization: str = "auto",
        device: str | torch.device = "cpu",
        **env_kwargs,
    ):
        if vector_env is None:
            if env_id is None:
                raise ValueError("GymVectorEnv needs an env_id or a vector_env")
            vector_env = make_vector_env(
                env_id, num_envs, max_episode_steps=max_episode_steps, vectorization=vectorization, **env_kwargs
            )
        if vector_env.metadata.get("autoreset_mode") != _DISABLED:
            raise ValueError(
                "GymVectorEnv needs a vector env with autoreset_mode=AutoresetMode.DISABLED and reset_mask "
                f"resets (see make_vector_env), got {vector_env.metadata.get('autoreset_mode')}"
            )
        num_envs = vector_env.num_envs
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self._env = vector_env
        self.env_id = env_id
        self.num_envs = num_envs
        n = torch.Size([num_envs])
        obs_spec = _space_spec(vector_env.single_observation_space, n, what="observation")
        self._obs_dtype = obs_spec.dtype
        self._obs_np_dtype = torch.empty((), dtype=obs_spec.dtype).numpy().dtype
        self._obs_shape = obs_spec.shape
        action_spec = _space_spec(vector_env.single_action_space, n, what="action")
        episode_reward = Unbounded(shape=(num_envs, 1), dtype=torch.float32)
        step_count = Bounded(low=0, high=_INT64_MAX, shape=(num_envs, 1), dtype=torch.int64)
        self.observation_spec = Composite(observation=obs_spec, episode_reward=episode_reward, step_count=step_count, shape=n)
        self.state_spec = Composite(episode_reward=episode_reward.clone(), step_count=step_count.clone(), shape=n)
        self.action_spec = action_spec
        self.reward_spec = Unbounded(shape=(num_envs, 1), dtype=torch.float32)
        self.done_spec = Composite(
            done=Categorical(2, shape=(num_envs, 1), dtype=torch.bool),
            terminated=Categorical(2, shape=(num_envs, 1), dtype=torch.bool),
            truncated=Categorical(2, shape=(num_envs, 1), dtype=torch.bool),
            shape=n,
        )
        self._on_cpu = self.device is None or self.device.type == "cpu"
        # sub-envs whose last step ended an episode (numpy bool [N] or None); hot-path state is
        # written through __dict__, past nn.Module.__setattr__
        self.__dict__["_finished"] = None
        self._col = (num_envs, 1)

    # ------------------------------------------------------------------ conversions
    def _obs(self, obs: np.ndarray) -> torch.Tensor:
        # one contiguous copy at most (CartPoleVectorEnv returns a transposed array, MuJoCo float64)
        out = torch.from_numpy(np.ascontiguousarray(obs, dtype=self._obs_np_dtype))
        return out if out.shape == self._obs_shape else out.reshape(self._obs_shape)

    def _action(self, tensordict: TensorDictBase) -> np.ndarray:
        action = tensordict.get("action")
        if not self._on_cpu:
            action = action.cpu()
        return action.numpy()

    # ------------------------------------------------------------------ EnvBase API
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        step_mask = tensordict.get("_step", None)
        if step_mask is not None:
            step_mask = step_mask.reshape(self.num_envs).cpu()
            if bool(step_mask.all()):
                step_mask = None
            else:
                self._prepare_partial_step(step_mask.numpy())
        obs, reward, terminated, truncated, _ = self._env.step(self._action(tensordict))
        col = self._col
        terminated = np.asarray(terminated, dtype=np.bool_)
        truncated = np.asarray(truncated, dtype=np.bool_)
        finished = terminated | truncated
        self.__dict__["_finished"] = finished
        # numpy reshapes (~0.3 us) rather than tensor views (~2 us)
        reward = torch.from_numpy(np.asarray(reward, dtype=np.float32).reshape(col))
        done = torch.from_numpy(finished.copy().reshape(col))  # its own memory, apart from self._finished
        terminated = torch.from_numpy(terminated.reshape(col))
        truncated = torch.from_numpy(truncated.reshape(col))
        episode_reward = tensordict.get("episode_reward", None)
        episode_reward = reward.clone() if episode_reward is None else episode_reward + reward
        step_count = tensordict.get("step_count", None)
        step_count = torch.ones(col, dtype=torch.int64) if step_count is None else step_count + 1
        out = TensorDict._new_unsafe(
            {
                "observation": self._obs(obs),
                "reward": reward,
                "done": done,
                "terminated": terminated,
                "truncated": truncated,
                "episode_reward": episode_reward,
                "step_count": step_count,
            },
            batch_size=self.batch_size,
        )
        if step_mask is not None:
            out = self._skip_unstepped(tensordict, out, step_mask)
        if not self._on_cpu:
            out = out.to(self.device)
        return out

    def _prepare_partial_step(self, step_mask: np.ndarray) -> None:
        """A ``"_step"`` mask (``rollout(break_when_all_done=True)``) may leave out finished sub-envs.

        The vector env steps all its sub-envs: the finished ones left out are restarted behind
        TorchRL's back first (autoreset is disabled), and their outputs are discarded.
        """
        skip = ~step_mask
        finished = self._finished if self._finished is not None else np.zeros(self.num_envs, dtype=np.bool_)
        if (skip & ~finished).any():
            raise NotImplementedError(
                "GymVectorEnv steps all sub-envs together: a '_step' mask can only leave out sub-envs whose "
                f"episode has ended, got _step={step_mask.tolist()} with finished={finished.tolist()}"
            )
        self._env.reset(options={"reset_mask": skip.copy()})

    def _skip_unstepped(self, tensordict: TensorDictBase, out: TensorDictBase, step_mask: torch.Tensor) -> TensorDictBase:
        """Outputs of the sub-envs outside ``step_mask``: their input state, reward 0 (TorchRL's skip)."""
        stepped = step_mask.view(self._col)
        for key in ("observation", "done", "terminated", "truncated", "episode_reward", "step_count"):
            new = out.get(key)
            old = tensordict.get(key, None)
            if old is None:
                continue
            mask = stepped.view(-1, *([1] * (new.ndim - 1)))
            out.set(key, torch.where(mask, new, old.to(new.device)))
        out.set("reward", out.get("reward").masked_fill(~stepped, 0.0))
        # the restarted sub-envs run a hidden episode: TorchRL still sees them finished
        self.__dict__["_finished"] = self._finished | ~step_mask.numpy()
        return out

    def _reset_obs(self, reset: torch.Tensor | np.ndarray | None, seed: int | None = None) -> np.ndarray:
        if isinstance(reset, torch.Tensor):
            reset = reset.reshape(self.num_envs).cpu().numpy()
        if reset is None or reset.all():
            obs, _ = self._env.reset(seed=seed)
            self.__dict__["_finished"] = None
        else:
            mask = reset.astype(np.bool_, copy=True)  # the vector env may keep or pop it
            obs, _ = self._env.reset(options={"reset_mask": mask})
            if self._finished is not None:
                self.__dict__["_finished"] = self._finished & ~reset
        return obs

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is not None and not bool(reset.any()):
            # nothing to reset: the caller keeps its entries where _reset is False
            obs = torch.zeros(self._obs_shape, dtype=self._obs_dtype)
        else:
            obs = self._obs(self._reset_obs(reset, kwargs.get("seed")))
        col = self._col
        out = TensorDict._new_unsafe(
            {
                "observation": obs,
                "episode_reward": torch.zeros(col, dtype=torch.float32),
                "step_count": torch.zeros(col, dtype=torch.int64),
                "done": torch.zeros(col, dtype=torch.bool),
                "terminated": torch.zeros(col, dtype=torch.bool),
                "truncated": torch.zeros(col, dtype=torch.bool),
            },
            batch_size=self.batch_size,
        )
        if not self._on_cpu:
            out = out.to(self.device)
        return out

    def _set_seed(self, seed: int | None) -> None:
        self._env.reset(seed=seed)
        self.__dict__["_finished"] = None

    # ------------------------------------------------------------------ fused hot path
    def _step_and_maybe_reset(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, TensorDictBase]:
        """``step`` + ``step_mdp`` + ``maybe_reset`` of :class:`~torchrl.envs.EnvBase` in one pass.

        Same outputs as the generic path for every entry the env owns (observation, episode
        statistics, done flags; root entries written by the policy are carried over as
        ``step_mdp`` does), without its per-step key bookkeeping and checks.
        """
        next_td = self._fused_step(tensordict)
        if next_td is None:
            return super()._step_and_maybe_reset(tensordict)
        # step_mdp: every root entry but "next", reward and done flags, then the env's own
        # entries (a dict built directly: a fifth of the cost of exclude() and six sets)
        root = {key: value for key, value in tensordict._tensordict.items() if key not in _NOT_CARRIED}
        new = next_td._tensordict
        finished = self._finished
        if finished.any():
            mask = new["done"]
            obs = self._obs(self._reset_obs(finished))
            nobs = new["observation"]
            root["observation"] = torch.where(mask.view(-1, *([1] * (nobs.ndim - 1))), obs, nobs)
            root["episode_reward"] = new["episode_reward"].masked_fill(mask, 0.0)
            root["step_count"] = new["step_count"].masked_fill(mask, 0)
            for key in ("done", "terminated", "truncated"):
                root[key] = torch.zeros(self._col, dtype=torch.bool)
        else:
            for key in ("observation", "episode_reward", "step_count", "done", "terminated", "truncated"):
                root[key] = new[key]
        return tensordict, TensorDict._new_unsafe(root, batch_size=tensordict.batch_size, device=tensordict.device)

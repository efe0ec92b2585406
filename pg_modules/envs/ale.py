"""A lean TorchRL env over ale_py's native multi-threaded :class:`~ale_py.vector_env.AtariVectorEnv`.

:class:`AleVectorEnv` steps the C++ ALE vector env directly (no :class:`~torchrl.envs.GymWrapper`,
no transforms): frame preprocessing (resize, grayscale, frame stack, max-pool, no-op starts, FIRE
on reset) runs in the native env, and the env computes ``episode_reward`` and ``step_count``
itself. Any ALE game: ``game`` takes a ROM id (``"breakout"``), its CamelCase name
(``"MontezumaRevenge"``) or a gymnasium id (``"ALE/Breakout-v5"``); see :func:`ale_game_name`.

Entries (batch size ``[N]`` = ``[num_envs]``)::

    observation                uint8 [N, stack, height, width] (grayscale), [N, stack, height, width, 3] (RGB)
                               standard setup: [N, 4, 84, 84]; AleVectorEnv.raw(...): [N, 1, 210, 160, 3]
    action                     int64 [N], Categorical(n) over the game's ALE minimal action set
    ("next", "reward")         float32 [N, 1]: the raw game score of the step (never clipped here)
    done/terminated/truncated  bool [N, 1] (root and "next")
    game_over                  bool [N, 1] (root and "next"; leave out with game_over_entry=False)
    episode_reward             float32 [N, 1]: score of the current game so far (root: before the step)
    step_count                 int64 [N, 1]: agent steps of the current game so far (root: before the step)

Episode semantics:

* ``terminated``: the game is over, or, with ``episodic_life=True``, a life was lost this step
  (the lives went down and are still > 0, as DeepMind's ``EpisodicLifeEnv``). ``truncated``: the
  game reached ``max_episode_frames`` emulator frames. ``done = terminated | truncated``.
* ``game_over``: the real game ended (game over, or truncated) and the native env restarted it.
  A lost life does not restart the game: the next root observation is the current frame.
* ``episode_reward`` / ``step_count`` run over the whole game (all its lives) and restart at 0
  only at ``game_over``; read them at ``("next", "game_over")`` for episode totals.

Resets follow TorchRL's semantics: at a done step ``("next", "observation")`` is the game's final
observation (the native ``info["final_obs"]``; the native env never renders the game-over frame,
so it repeats the previous step's newest frame) and the root observation after
:meth:`~torchrl.envs.EnvBase.step_and_maybe_reset` is the new game's first. :meth:`set_seed`
resets the native env with that seed (sub-env ``i`` gets ``seed + i``); the same seed and actions
give identical rollouts.

Example:
    >>> env = AleVectorEnv("Breakout", num_envs=2, seed=0)
    >>> td = env.rollout(5)
    >>> td["observation"].shape, td["observation"].dtype, env.action_spec.space.n
    (torch.Size([2, 5, 4, 84, 84]), torch.uint8, 4)
    >>> td["next", "step_count"][:, -1].squeeze(-1).tolist(), sorted(env.full_done_spec.keys())
    ([5, 5], ['done', 'game_over', 'terminated', 'truncated'])
    >>> env.close()
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from pg_modules.envs.ale_games import ale_game_name
from pg_modules.envs.lean import LeanVectorEnv

if TYPE_CHECKING:
    from tensordict import NestedKey
    from tensordict.base import CompatibleType

__all__ = ["AleVectorEnv", "NATIVE_SETTINGS", "RAW_FRAMES", "make_native_vector_env"]

_INT64_MAX = torch.iinfo(torch.int64).max

#: settings of :meth:`AleVectorEnv.raw`: the raw RGB last frame of each frameskip, as
#: ``gymnasium.make("ALE/<Game>-v5")`` returns it (no resize, grayscale, max-pool, no-op or FIRE reset)
RAW_FRAMES: dict[str, Any] = {
    "height": 210,
    "width": 160,
    "grayscale": False,
    "stack": 1,
    "maxpool": False,
    "noop_max": 0,
    "fire_reset": False,
}


def _resolve_num_threads(num_threads: int, num_envs: int) -> int:
    """``0`` -> one thread per usable CPU core, at most ``num_envs``."""
    if num_threads > 0:
        return num_threads
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, num_envs))


#: the settings of :func:`make_native_vector_env` and their defaults (:class:`AleVectorEnv`'s, the
#: standard Atari setup)
NATIVE_SETTINGS: dict[str, Any] = {
    "frameskip": 4,
    "repeat_action_probability": 0.25,
    "noop_max": 30,
    "stack": 4,
    "height": 84,
    "width": 84,
    "grayscale": True,
    "maxpool": True,
    "fire_reset": True,
    "max_episode_frames": 108_000,
    "num_threads": 0,
    "full_action_space": False,
}


def make_native_vector_env(game: str, num_envs: int, **settings):
    """The native :class:`~ale_py.vector_env.AtariVectorEnv` behind :class:`AleVectorEnv`.

    Same-step autoreset, raw rewards (``reward_clipping=False``), no native episodic life or
    life-loss signal. Not seeded: call ``reset(seed=...)``.

    Args:
        game (str): ROM id, CamelCase name or gymnasium id of the game (:func:`ale_game_name`).
        num_envs (int): number of sub-envs.
        **settings: any of :data:`NATIVE_SETTINGS` (:class:`AleVectorEnv`'s keyword arguments of
            the same names); the others keep their defaults.

    Returns:
        The native vector env.

    Example:
        >>> import numpy as np
        >>> venv = make_native_vector_env("Pong", 2)
        >>> obs, info = venv.reset(seed=0)
        >>> obs.shape, sorted(info)
        ((2, 4, 84, 84), ['env_id', 'episode_frame_number', 'frame_number', 'lives'])
        >>> venv.close()
    """
    import gymnasium as gym
    from ale_py.vector_env import AtariVectorEnv

    unknown = sorted(set(settings) - set(NATIVE_SETTINGS))
    if unknown:
        raise TypeError(f"make_native_vector_env() got an unexpected keyword argument {unknown[0]!r}")
    cfg = {**NATIVE_SETTINGS, **settings}
    return AtariVectorEnv(
        ale_game_name(game),
        num_envs,
        num_threads=_resolve_num_threads(cfg["num_threads"], num_envs),
        max_num_frames_per_episode=cfg["max_episode_frames"],
        repeat_action_probability=cfg["repeat_action_probability"],
        full_action_space=cfg["full_action_space"],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
        img_height=cfg["height"],
        img_width=cfg["width"],
        grayscale=cfg["grayscale"],
        stack_num=cfg["stack"],
        frameskip=cfg["frameskip"],
        maxpool=cfg["maxpool"],
        noop_max=cfg["noop_max"],
        episodic_life=False,
        life_loss_info=False,
        reward_clipping=False,
        use_fire_reset=cfg["fire_reset"],
    )


class AleVectorEnv(LeanVectorEnv):
    """ALE games as a batched TorchRL env over the native ALE vector env (see the module docstring).

    Args:
        game: ROM id, CamelCase name or gymnasium id of the game (:func:`ale_game_name`).
            Defaults to ``"Pong"``.
        num_envs: number of sub-envs (the batch size). Defaults to 8.

    Keyword Args:
        frameskip: emulator frames per agent step, the action repeated. Defaults to 4.
        repeat_action_probability: sticky actions, per emulator frame (ALE v5: 0.25). Defaults to 0.25.
        noop_max: a reset plays a random number of no-op frames, at most this many (0: none).
            Defaults to 30.
        stack: frames stacked in an observation (channel dim). Defaults to 4.
        height, width: observation frame size (``cv2.INTER_AREA`` resize of the 210x160
            screen). Defaults to 84, 84.
        grayscale: grayscale frames, else RGB (a trailing dim of 3). Defaults to ``True``.
        maxpool: each frame is the pixel max of the last two emulator frames of the step.
            Defaults to ``True``.
        fire_reset: press FIRE after a reset in games whose minimal action set has FIRE.
            Defaults to ``True``.
        episodic_life: ``terminated`` at a lost life (the game goes on; ``game_over`` marks its
            end). Defaults to ``False``.
        max_episode_frames: truncation limit of a game, in emulator frames. Defaults to 108000.
        num_threads: native worker threads; 0: one per usable core, at most ``num_envs``.
            Defaults to 0.
        full_action_space: the 18 ALE actions instead of the game's minimal set. Defaults to ``False``.
        game_over_entry: whether the ``"game_over"`` done entry exists. Defaults to ``True``.
        seed: if not ``None``, :meth:`set_seed` it at construction. Defaults to ``None`` (call
            ``set_seed`` or ``reset`` before stepping).
        device: device of the output tensors (stepping is on the CPU); ``None``: a device-less
            env. Defaults to ``"cpu"``.

    Attributes:
        game (str): the ROM id; ``action_meanings`` (list of str): the ALE names of the actions.

    Example:
        >>> env = AleVectorEnv.raw("Pong", num_envs=2, seed=0)
        >>> env.reset()["observation"].shape, env.action_meanings
        (torch.Size([2, 1, 210, 160, 3]), ['NOOP', 'FIRE', 'RIGHT', 'LEFT', 'RIGHTFIRE', 'LEFTFIRE'])
        >>> env.close()
    """

    def __init__(
        self,
        game: str = "Pong",
        num_envs: int = 8,
        *,
        frameskip: int = 4,
        repeat_action_probability: float = 0.25,
        noop_max: int = 30,
        stack: int = 4,
        height: int = 84,
        width: int = 84,
        grayscale: bool = True,
        maxpool: bool = True,
        fire_reset: bool = True,
        episodic_life: bool = False,
        max_episode_frames: int = 108_000,
        num_threads: int = 0,
        full_action_space: bool = False,
        game_over_entry: bool = True,
        seed: int | None = None,
        device: str | torch.device | None = "cpu",
    ):
        for name, value, low in (
            ("frameskip", frameskip, 1),
            ("stack", stack, 1),
            ("noop_max", noop_max, 0),
            ("height", height, 1),
            ("width", width, 1),
            ("num_envs", num_envs, 1),
            ("max_episode_frames", max_episode_frames, 1),
            ("num_threads", num_threads, 0),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"AleVectorEnv: {name} must be an integer >= {low}, got {value!r}")
        if not 0.0 <= repeat_action_probability <= 1.0:
            raise ValueError(f"AleVectorEnv: repeat_action_probability must be in [0, 1], got {repeat_action_probability}")
        self.game = ale_game_name(game)
        venv = make_native_vector_env(
            self.game,
            num_envs,
            frameskip=frameskip,
            repeat_action_probability=repeat_action_probability,
            noop_max=noop_max,
            stack=stack,
            height=height,
            width=width,
            grayscale=grayscale,
            maxpool=maxpool,
            fire_reset=fire_reset,
            max_episode_frames=max_episode_frames,
            num_threads=num_threads,
            full_action_space=full_action_space,
        )
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self._env = venv
        self.num_envs = num_envs
        self.episodic_life = bool(episodic_life)
        self.game_over_entry = bool(game_over_entry)
        self.action_meanings = [a.name.removeprefix("PLAYER_A_") for a in venv.ale.get_action_set()]
        n = torch.Size([num_envs])
        col = (num_envs, 1)
        obs_shape = torch.Size([num_envs, *venv.single_observation_space.shape])
        self.observation_spec = Composite(
            observation=Bounded(low=0, high=255, shape=obs_shape, dtype=torch.uint8),
            episode_reward=Unbounded(shape=col, dtype=torch.float32),
            step_count=Bounded(low=0, high=_INT64_MAX, shape=col, dtype=torch.int64),
            shape=n,
        )
        self.action_spec = Categorical(int(venv.single_action_space.n), shape=n, dtype=torch.int64)
        self.reward_spec = Unbounded(shape=col, dtype=torch.float32)
        flags = ("done", "terminated", "truncated") + (("game_over",) if self.game_over_entry else ())
        self.done_spec = Composite({k: Categorical(2, shape=col, dtype=torch.bool) for k in flags}, shape=n)
        self._flags = flags
        self._col = col
        self._on_cpu = self.device is None or self.device.type == "cpu"
        self._init_state(None, None)
        if seed is not None:
            self.set_seed(seed)

    @classmethod
    def raw(cls, game: str = "Pong", num_envs: int = 8, **kwargs) -> AleVectorEnv:
        """Raw frames: ``observation`` uint8 ``[N, 1, 210, 160, 3]``, the RGB last frame of each frameskip,
        as ``gymnasium.make("ALE/<Game>-v5")`` gives it (:data:`RAW_FRAMES` settings; ``kwargs`` may
        override any of them and set the others)."""
        return cls(game, num_envs, **{**RAW_FRAMES, **kwargs})

    # ------------------------------------------------------------------ state
    def _init_state(self, obs: np.ndarray | None, lives: np.ndarray | None) -> None:
        """Fresh games in every sub-env (after a full native reset); the hot-path state is written
        through ``__dict__``, past ``nn.Module.__setattr__``."""
        n, col = self.num_envs, self._col
        d = self.__dict__
        d["_started"] = obs is not None
        d["_obs"] = None if obs is None else torch.from_numpy(obs)  # root observation after a reset
        d["_lives"] = np.zeros(n, dtype=np.int32) if lives is None else np.asarray(lives, dtype=np.int32).copy()
        d["_ret"] = torch.zeros(col, dtype=torch.float32)  # score of the current games
        d["_len"] = torch.zeros(col, dtype=torch.int64)  # agent steps of the current games
        d["_finished"] = np.zeros(n, dtype=np.bool_)  # done at the last step, not reset since
        d["_stale"] = np.zeros(n, dtype=np.bool_)  # stepped behind TorchRL's back (a "_step" mask)

    def _full_reset(self, seed: int | None = None) -> None:
        obs, info = self._env.reset(seed=seed)
        self._init_state(obs, info["lives"])

    def _native_reset(self, mask: np.ndarray) -> None:
        """New games in the sub-envs of ``mask`` (the others keep theirs)."""
        obs, info = self._env.reset(options={"reset_mask": mask.copy()})
        d = self.__dict__
        d["_obs"] = torch.from_numpy(obs)
        d["_lives"] = np.where(mask, info["lives"], self._lives).astype(np.int32)
        m = torch.from_numpy(mask).view(self._col)
        d["_ret"] = self._ret.masked_fill(m, 0.0)
        d["_len"] = self._len.masked_fill(m, 0)
        d["_stale"] = self._stale & ~mask

    # ------------------------------------------------------------------ EnvBase API
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not self._started:
            self._full_reset()
        step_mask = tensordict.get("_step", None)
        if step_mask is not None:
            step_mask = step_mask.reshape(self.num_envs).cpu().numpy()
            if step_mask.all():
                step_mask = None
            else:
                self._check_partial_step(step_mask)
        if self._stale.any():  # stepped again after a hidden step: start them afresh first
            stepped = self._stale if step_mask is None else self._stale & step_mask
            if stepped.any():
                self._native_reset(stepped)
        action = tensordict.get("action")
        if not self._on_cpu:
            action = action.cpu()
        obs, reward, terminated, truncated, info = self._env.step(action.reshape(self.num_envs).numpy())
        col, d = self._col, self.__dict__
        game_over = terminated | truncated  # the native env restarted these games
        lives = info["lives"]
        if self.episodic_life:
            life_lost = (lives < self._lives) & (lives > 0) & ~game_over
            terminated = terminated | life_lost
        d["_lives"] = lives
        done = terminated | truncated
        root_obs = torch.from_numpy(obs)
        any_over = bool(game_over.any())
        if any_over:  # final observations of the finished games
            over = torch.from_numpy(game_over)
            finished = over.nonzero().squeeze(1)
            next_obs = root_obs.clone()
            next_obs[finished] = torch.from_numpy(info["final_obs"])[finished]
        else:
            next_obs = root_obs
        reward = torch.from_numpy(reward.astype(np.float32)).view(col)
        ret, length = self._ret + reward, self._len + 1
        entries: dict[NestedKey, CompatibleType] = {
            "observation": next_obs,
            "reward": reward,
            "done": torch.from_numpy(done).view(col),
            "terminated": torch.from_numpy(terminated).view(col),
            "truncated": torch.from_numpy(truncated).view(col),
            "episode_reward": ret,
            "step_count": length,
        }
        if self.game_over_entry:
            entries["game_over"] = torch.from_numpy(game_over).view(col)
        if any_over:  # the new games start at 0
            over = over.view(col)
            d["_ret"], d["_len"] = ret.masked_fill(over, 0.0), length.masked_fill(over, 0)
        else:
            d["_ret"], d["_len"] = ret, length
        d["_obs"] = root_obs
        d["_finished"] = done.copy()
        out: TensorDictBase = TensorDict._new_unsafe(entries, batch_size=self.batch_size)
        if step_mask is not None:
            out = self._skip_unstepped(tensordict, out, step_mask)
        if not self._on_cpu:
            out = out.to(self.device)
        return out

    def _check_partial_step(self, step_mask: np.ndarray) -> None:
        """A ``"_step"`` mask (``rollout(break_when_all_done=True)``) may only leave out finished
        sub-envs: the native env steps them all, so the ones left out play on hidden."""
        if (~step_mask & ~self._finished).any():
            raise NotImplementedError(
                "AleVectorEnv steps all sub-envs together: a '_step' mask can only leave out sub-envs whose "
                f"episode has ended, got _step={step_mask.tolist()} with finished={self._finished.tolist()}"
            )

    def _skip_unstepped(self, tensordict: TensorDictBase, out: TensorDictBase, step_mask: np.ndarray) -> TensorDictBase:
        """Outputs of the sub-envs outside ``step_mask``: their input state, reward 0 (TorchRL's skip)."""
        skipped = torch.from_numpy(~step_mask).view(self._col)
        for key in ("observation", "episode_reward", "step_count", *self._flags):
            old = tensordict.get(key, None)
            if old is None:
                continue
            new = out.get(key)
            out.set(key, torch.where(skipped.view(-1, *([1] * (new.ndim - 1))), old.to(new.device), new))
        out.set("reward", out.get("reward").masked_fill(skipped, 0.0))
        # they play on hidden: a new game before TorchRL sees them again
        d = self.__dict__
        d["_finished"] = self._finished | ~step_mask
        d["_stale"] = self._stale | ~step_mask
        return out

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None or not self._started:
            self._full_reset(kwargs.get("seed"))
        else:
            mask = reset.reshape(self.num_envs).cpu().numpy()
            # finished games need nothing: the native env already restarted a game that ended
            # (its first frame is in self._obs), and a lost life goes on from the current frame
            fresh = mask & (~self._finished | self._stale)
            if fresh.any():
                self._native_reset(fresh)
            d = self.__dict__
            d["_finished"] = self._finished & ~mask
        col = self._col
        entries: dict[NestedKey, CompatibleType] = {
            "observation": self._obs,
            "episode_reward": self._ret.clone(),
            "step_count": self._len.clone(),
        }
        for key in self._flags:
            entries[key] = torch.zeros(col, dtype=torch.bool)
        out = TensorDict._new_unsafe(entries, batch_size=self.batch_size)
        if not self._on_cpu:
            out = out.to(self.device)
        return out

    def _set_seed(self, seed: int | None) -> None:
        self._full_reset(seed)

    # ------------------------------------------------------------------ fused hot path
    def _step_and_maybe_reset(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, TensorDictBase]:
        """``step`` + ``step_mdp`` + ``maybe_reset`` of :class:`~torchrl.envs.EnvBase` in one pass.

        Same outputs as the generic path for every entry the env owns; root entries written by
        the policy are carried over as ``step_mdp`` does.
        """
        next_td = self._fused_step(tensordict)
        if next_td is None:
            return super()._step_and_maybe_reset(tensordict)
        root = tensordict.exclude("next", "reward", "_reset", *self._flags)
        root._set_str("observation", self._obs, validated=True, inplace=False)
        root._set_str("episode_reward", self._ret, validated=True, inplace=False)
        root._set_str("step_count", self._len, validated=True, inplace=False)
        finished = self._finished
        if finished.any():
            self.__dict__["_finished"] = np.zeros(self.num_envs, dtype=np.bool_)
            for key in self._flags:
                root._set_str(key, torch.zeros(self._col, dtype=torch.bool), validated=True, inplace=False)
        else:
            for key in self._flags:
                root._set_str(key, next_td._get_str(key, None), validated=True, inplace=False)
        return tensordict, root

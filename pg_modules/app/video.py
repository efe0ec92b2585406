"""Evaluation videos: deterministic episodes on one rendering env, written to mp4.

:func:`make_video_env` builds, for an ``env`` config, a :class:`VideoEnv`: the evaluation env with
one sub-env (observation normalisation frozen on the training statistics, as
:func:`~pg_modules.app.builders.envs.make_eval_env`) and a source of RGB frames:

* ``gym`` / ``gym_wrapper`` backends (classic control, MuJoCo): the gymnasium env made with
  ``render_mode="rgb_array"`` (:func:`~pg_modules.app.builders.envs.make_env` with ``render=True``), one
  ``render()`` per step. MuJoCo needs an OpenGL backend: on a Linux machine without a display and
  without ``MUJOCO_GL`` set, ``MUJOCO_GL=egl`` is chosen, ``osmesa`` where EGL fails;
* ``pong`` (Karpathy's setup): the raw 210x160 RGB ALE frame the preprocessing starts from;
* ``atari`` (84x84 grayscale stacks): the ALE's 210x160 RGB screen from a second native ALE env
  of the same game, settings and seed, stepped with the same actions: the two emulators run in
  lockstep (same no-op starts, sticky-action draws and frameskip; checked in the tests).

The ALE never renders the frame on which a game ends (:mod:`pg_modules.envs.ale`), so ALE videos
stop at the frame before it. :func:`record_video` plays ``episodes`` deterministic episodes (each
capped at ``max_steps`` agent steps, from the same seed at every call) and :func:`write_mp4`
encodes the frames with imageio's ffmpeg plugin (``pip install imageio imageio-ffmpeg``), H.264 at
the env's real-time frame rate (``render_fps``; ALE: 60 / frameskip).

Example:
    >>> import tempfile, imageio.v2 as imageio
    >>> from omegaconf import OmegaConf
    >>> from tensordict.nn import TensorDictModule
    >>> cfg = OmegaConf.create({"backend": "gym", "id": "InvertedPendulum-v5", "num_envs": 8})
    >>> env = make_video_env(cfg, seed=0)
    >>> policy = TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], 1), ["observation"], ["action"])
    >>> path = record_video(env, policy, f"{tempfile.mkdtemp()}/eval.mp4", max_steps=10)["path"]
    >>> env.close()
    >>> reader = imageio.get_reader(path); frames = [f for f in reader]; reader.close()
    >>> len(frames), frames[0].shape
    (11, (480, 480, 3))
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, ExplorationType, TransformedEnv, set_exploration_type
from torchrl.envs.utils import step_mdp

from pg_modules.app.builders.envs import ATARI_KEYS, GYM_BACKENDS, atari_game, atari_settings, make_eval_env
from pg_modules.utils import missing_package

__all__ = ["VIDEO_DIR", "VideoEnv", "make_video_env", "record_video", "video_requirement", "write_mp4"]

#: the run folder's video folder
VIDEO_DIR = "videos"
#: the OpenGL backends MuJoCo is tried with on a headless machine, in order
HEADLESS_GL = ("egl", "osmesa")


def video_requirement() -> str | None:
    """Whether mp4 files can be written here (imageio and its ffmpeg plugin import).

    Returns:
        ``None`` when they can, else a one-line ``pip install`` hint.

    Example:
        >>> video_requirement() is None
        True
    """
    return missing_package("eval.video", "imageio", "imageio_ffmpeg", install="pip install imageio imageio-ffmpeg")


def write_mp4(frames: list[np.ndarray], path: str | Path, fps: float) -> Path:
    """Writes RGB frames to an H.264 mp4, atomically (a temporary file renamed).

    Odd heights or widths are padded by one edge row/column (H.264 in yuv420p needs even sizes).

    Args:
        frames (list of np.ndarray): uint8 ``[H, W, 3]`` frames.
        path (str or Path): the mp4 file.
        fps (float): the frame rate.

    Returns:
        ``path``, as a :class:`~pathlib.Path`.

    Example:
        >>> import tempfile, imageio.v2 as imageio
        >>> frames = [np.full((21, 30, 3), 10 * i, dtype=np.uint8) for i in range(5)]
        >>> path = write_mp4(frames, f"{tempfile.mkdtemp()}/clip.mp4", fps=10)
        >>> reader = imageio.get_reader(path); back = [f for f in reader]; reader.close()
        >>> len(back), back[0].shape
        (5, (22, 30, 3))
    """
    import imageio.v2 as imageio

    if not frames:
        raise ValueError("write_mp4: no frames")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".video-", suffix=".mp4")
    os.close(fd)
    try:
        writer = imageio.get_writer(tmp, format="FFMPEG", fps=fps, codec="libx264", macro_block_size=1, ffmpeg_log_level="error")
        try:
            for frame in frames:
                frame = np.asarray(frame, dtype=np.uint8)
                pad = ((0, frame.shape[0] % 2), (0, frame.shape[1] % 2), (0, 0))
                writer.append_data(np.pad(frame, pad, mode="edge") if any(p[1] for p in pad) else frame)
        finally:
            writer.close()
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


class VideoEnv:
    """A one-sub-env TorchRL env and its RGB screen.

    Args:
        env: the env the policy plays (batch size ``[1]``).
        screen: returns the current RGB frame (uint8 ``[H, W, 3]``).
        fps: real-time frame rate of one agent step per frame.
        seed: every :meth:`reset` with ``seed=True`` starts from this seed.
        twin: an object with ``reset(seed)`` and ``step(action)`` (the RGB ALE env of an
            ``atari`` config), called beside the env's own resets and steps.
        ends_unrendered: the frame of the step that ends an episode is not the episode's (ALE:
            the native env has restarted the game); such frames are left out.
    """

    def __init__(
        self,
        env: EnvBase,
        screen: Callable[[], np.ndarray],
        fps: float,
        seed: int,
        twin=None,
        ends_unrendered: bool = False,
    ):
        self.env, self.screen, self.fps, self.seed = env, screen, fps, seed
        self.twin, self.ends_unrendered = twin, ends_unrendered

    def reset(self, seed: bool = False) -> TensorDictBase:
        if seed:
            self.env.set_seed(self.seed)
            if self.twin is not None:
                self.twin.reset(self.seed)
        if self.twin is not None:
            self.twin.reset(None)
        return self.env.reset()

    def step(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = self.env.step(tensordict)
        if self.twin is not None:
            self.twin.step(tensordict.get("action"))
        return tensordict

    def close(self) -> None:
        self.env.close()
        if self.twin is not None:
            self.twin.close()


class _AleScreen:
    """The RGB screen of an ``atari`` env: a native ALE env of one sub-env with the env config's
    game and settings but raw 210x160 RGB frames (no stack, no max-pool), reset and stepped in
    lockstep with the agent's env."""

    def __init__(self, cfg):
        from pg_modules.envs.ale import RAW_FRAMES, make_native_vector_env

        kwargs = atari_settings(cfg)
        kwargs.pop("episodic_life")
        kwargs.update({key: RAW_FRAMES[key] for key in ("height", "width", "grayscale", "stack", "maxpool")}, num_threads=1)
        self.venv = make_native_vector_env(atari_game(cfg), 1, **kwargs)
        self.obs = self.reward = None

    def reset(self, seed: int | None) -> None:
        self.obs, _ = self.venv.reset(seed=seed)

    def step(self, action: torch.Tensor) -> None:
        self.obs, self.reward = self.venv.step(action.reshape(1).cpu().numpy())[:2]

    def frame(self) -> np.ndarray:
        return self.obs[0, -1]

    def close(self) -> None:
        self.venv.close()


def _headless() -> bool:
    return sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _gym_vector(env: EnvBase):
    """The gymnasium vector env under a ``gym`` / ``gym_wrapper`` TorchRL env."""
    base = env.base_env if isinstance(env, TransformedEnv) else env
    return base._env


def make_video_env(cfg, train_env: EnvBase | None = None, *, seed: int = 0) -> VideoEnv:
    """The :class:`VideoEnv` of an ``env`` config (module docstring).

    Args:
        cfg: the ``env`` config node.
        train_env (EnvBase, optional): lends its observation-normalisation statistics (``None``: a
            fresh env's, for configs without it).
        seed (int, optional): the seed of every seeded reset. Defaults to 0.

    Returns:
        The :class:`VideoEnv`; a ``ValueError`` for a backend without videos.

    Example:
        >>> from omegaconf import OmegaConf
        >>> video = make_video_env(OmegaConf.create({"backend": "atari", "game": "Breakout", "num_envs": 8}), seed=0)
        >>> video.env.batch_size, video.reset(seed=True)["observation"].shape, video.screen().shape
        (torch.Size([1]), torch.Size([1, 4, 84, 84]), (210, 160, 3))
        >>> video.close()
    """
    if cfg.backend in GYM_BACKENDS:
        env = _render_env(cfg, train_env, seed)
        vector = _gym_vector(env)
        return VideoEnv(env, lambda: vector.envs[0].render(), float(vector.envs[0].metadata.get("render_fps") or 30), seed)
    if cfg.backend == "pong":
        env = make_eval_env(cfg, train_env, seed=seed, num_envs=1)
        base = env.base_env
        fps = 60.0 / cfg.get("frameskip", 4)
        return VideoEnv(env, lambda: base._obs[0, -1].numpy(), fps, seed, ends_unrendered=True)
    if cfg.backend == "atari":
        env = make_eval_env(cfg, train_env, seed=seed, num_envs=1)
        twin = _AleScreen(cfg)
        fps = 60.0 / (cfg.get("frameskip", None) or ATARI_KEYS["frameskip"])
        return VideoEnv(env, twin.frame, fps, seed, twin=twin, ends_unrendered=True)
    raise ValueError(f"no video for env.backend {cfg.backend!r}")


def _render_env(cfg, train_env, seed):
    """The ``render_mode="rgb_array"`` evaluation env, its first frame drawn: on a headless Linux
    machine with ``MUJOCO_GL`` unset, MuJoCo is tried with EGL, then OSMesa. A ``RuntimeError``
    (one line) when it cannot render (classic control without ``pygame``, no OpenGL backend)."""
    backends = HEADLESS_GL if "MUJOCO_GL" not in os.environ and _headless() else (None,)
    errors = []
    for backend in backends:
        if backend is not None:
            os.environ["MUJOCO_GL"] = backend
        env = make_eval_env(cfg, train_env, seed=seed, num_envs=1, render=True)
        try:
            env.reset()
            frame = _gym_vector(env).envs[0].render()
            if frame is None or np.asarray(frame).ndim != 3:
                raise RuntimeError(f"render() gave {type(frame).__name__}, not an RGB frame")
            return env
        except gym.error.DependencyNotInstalled as error:  # e.g. pygame for classic control
            env.close()
            raise RuntimeError(f"{cfg.id} cannot render: {str(error).strip()}") from error
        except Exception as error:  # noqa: BLE001 - the GL backends fail in many ways
            env.close()
            errors.append(
                f"MUJOCO_GL={backend}: {type(error).__name__}: {str(error).strip().splitlines()[0] if str(error).strip() else ''}"
            )
            if backend is not None:
                del os.environ["MUJOCO_GL"]
    raise RuntimeError(
        f"{cfg.id} cannot render ({'; '.join(errors)}); MuJoCo needs MUJOCO_GL=egl (GPU or Mesa EGL) "
        "or MUJOCO_GL=osmesa (apt-get install libosmesa6) on a machine without a display"
    )


@torch.no_grad()
def record_video(video_env: VideoEnv, policy, path: str | Path, *, max_steps: int, episodes: int = 1) -> dict:
    """Plays deterministic episodes of ``policy`` on ``video_env`` and writes their frames to an mp4.

    Args:
        video_env (VideoEnv): the env and its screen; the first episode starts from its seed.
        policy: the policy (run under ``ExplorationType.DETERMINISTIC``).
        path (str or Path): the mp4 file.
        max_steps (int): agent steps per episode at most.
        episodes (int, optional): how many episodes. Defaults to 1.

    Returns:
        ``{"path", "frames", "returns"}`` (the raw episode totals).

    Example:
        >>> import tempfile
        >>> from omegaconf import OmegaConf
        >>> from tensordict.nn import TensorDictModule
        >>> env = make_video_env(OmegaConf.create({"backend": "atari", "game": "Pong", "num_envs": 1}))
        >>> policy = TensorDictModule(lambda obs: torch.zeros(obs.shape[:-3], dtype=torch.long), ["observation"], ["action"])
        >>> out = record_video(env, policy, f"{tempfile.mkdtemp()}/pong.mp4", max_steps=5)
        >>> env.close()
        >>> out["frames"], out["returns"]
        (6, [0.0])
    """
    frames: list[np.ndarray] = []
    returns: list[float] = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for episode in range(episodes):
            tensordict = video_env.reset(seed=episode == 0)
            frames.append(np.array(video_env.screen()))
            total = 0.0
            for _ in range(max_steps):
                tensordict = video_env.step(policy(tensordict))
                done = bool(tensordict.get(("next", "done")).any())
                total = float(tensordict.get(("next", "episode_reward")).reshape(-1)[0])
                if not (done and video_env.ends_unrendered):
                    frames.append(np.array(video_env.screen()))
                if done:
                    break
                tensordict = step_mdp(tensordict)
            returns.append(total)
    write_mp4(frames, path, video_env.fps)
    return {"path": Path(path), "frames": len(frames), "returns": returns}

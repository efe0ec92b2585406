"""Evaluation videos (pg_modules.app.video): real envs, real mp4 files read back with imageio."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import step_mdp

from pg_modules.app.config import ConfigError
from pg_modules.app.config.validation import validate
from pg_modules.app.schemas.run import check_video
from pg_modules.app.trainers import trainer_class
from pg_modules.app.video import make_video_env, record_video
from tests.helpers import compose_cfg

imageio = pytest.importorskip("imageio.v2")
pytest.importorskip("imageio_ffmpeg")


def read_mp4(path):
    reader = imageio.get_reader(str(path))
    try:
        return np.stack([frame for frame in reader]), reader.get_meta_data()["fps"]
    finally:
        reader.close()


def constant_policy(action):
    """Always ``action`` (a discrete index, or a force for a 1-D continuous action)."""
    if isinstance(action, float):
        return TensorDictModule(lambda obs: torch.full((obs.shape[0], 1), action), ["observation"], ["action"])
    return TensorDictModule(lambda obs: torch.full((obs.shape[0],), action, dtype=torch.int64), ["observation"], ["action"])


def mujoco_video_env(cfg, **kwargs):
    try:
        return make_video_env(cfg, **kwargs)
    except RuntimeError as error:  # no working OpenGL backend (neither EGL nor OSMesa) on this machine
        pytest.skip(f"MuJoCo cannot render here: {error}")


def test_mujoco_episode_is_recorded_and_read_back(tmp_path):
    cfg = compose_cfg("env=inverted_pendulum").env
    video_env = mujoco_video_env(cfg, seed=0)
    try:
        capped = record_video(video_env, constant_policy(0.0), tmp_path / "capped.mp4", max_steps=12)
        # pushed at 0.5 the pole falls (terminated) within a few steps: the video ends there
        fallen = record_video(video_env, constant_policy(0.5), tmp_path / "fallen.mp4", max_steps=50)
    finally:
        video_env.close()
    frames, fps = read_mp4(capped["path"])
    assert frames.shape == (13, 480, 480, 3) and capped["frames"] == 13  # the reset frame + one per step
    assert fps == pytest.approx(25)  # InvertedPendulum-v5's real time (dt = 0.04 s)
    assert frames.mean() > 1, "a lit scene, not a black frame"
    fell, _ = read_mp4(fallen["path"])
    assert 3 <= len(fell) == fallen["frames"] < 51
    assert np.abs(fell[-1].astype(int) - fell[0]).mean() > 0.05, "the cart and pole moved"


def test_pong_episode_is_the_raw_rgb_screen_capped_at_max_steps(tmp_path):
    cfg = compose_cfg("env=pong").env
    video_env = make_video_env(cfg, seed=3)
    try:
        first = record_video(video_env, constant_policy(1), tmp_path / "a.mp4", max_steps=100)
        again = record_video(video_env, constant_policy(1), tmp_path / "b.mp4", max_steps=100)
        video_env.reset(seed=True)
        screen = video_env.screen()  # the raw frame at the reset of every video
    finally:
        video_env.close()
    frames, fps = read_mp4(first["path"])
    assert frames.shape == (101, 210, 160, 3) and fps == pytest.approx(15)  # 60 Hz / frameskip 4
    assert screen.shape == (210, 160, 3) and np.abs(frames[0].astype(int) - screen).mean() < 4  # H.264 is lossy
    assert (np.abs(frames[1:].astype(int) - frames[:-1]).mean(axis=(1, 2, 3)) > 0).mean() > 0.5, "the ball moves"
    # every call starts from the same seed: the same episode
    assert np.array_equal(frames, read_mp4(again["path"])[0])


def test_atari_screen_runs_in_lockstep_with_the_agents_env(tmp_path):
    """The RGB twin of an 84x84 grayscale env: same scores at the same steps, and its screen,
    grayscaled and resized, is the agent's newest frame."""
    cv2 = pytest.importorskip("cv2")
    cfg = compose_cfg("env=atari", "env.game=Pong").env
    video_env = make_video_env(cfg, seed=5)
    rng = np.random.default_rng(0)
    try:
        td = video_env.reset(seed=True)
        agent_rewards, twin_rewards, gaps = [], [], []
        for _ in range(250):
            td["action"] = torch.as_tensor(rng.integers(0, 6, size=1))
            td = video_env.step(td)
            agent_rewards.append(float(td["next", "reward"]))
            twin_rewards.append(float(video_env.twin.reward[0]))
            gray = cv2.resize(cv2.cvtColor(video_env.screen(), cv2.COLOR_RGB2GRAY), (84, 84), interpolation=cv2.INTER_AREA)
            gaps.append(np.abs(gray.astype(int) - td["next", "observation"][0, -1].numpy()).mean())
            td = step_mdp(td)
        out = record_video(video_env, constant_policy(2), tmp_path / "atari.mp4", max_steps=40)
    finally:
        video_env.close()
    assert any(agent_rewards) and agent_rewards == twin_rewards, "the same points at the same steps"
    # the agent's frames are max-pooled over two emulator frames, the screen is the last one
    # (measured: median 0.04 in lockstep, 0.46 with the twin on another seed)
    assert np.median(gaps) < 0.15, f"screen and agent frames differ: median gap {np.median(gaps):.2f}"
    frames, _ = read_mp4(out["path"])
    assert frames.shape == (41, 210, 160, 3)


def test_trainer_writes_an_eval_video_per_evaluation(tmp_path):
    cfg = compose_cfg(
        "env=inverted_pendulum",
        "env.num_envs=2",
        "total_frames=200",
        "collector.episodes_per_batch=2",
        "collector.frames_per_batch=64",
        "eval.interval_frames=100",
        "eval.episodes=1",
        "eval.max_steps=8",
        "eval.video=true",
        "eval.video_episodes=2",
        "logger.progress_bar=false",
        "checkpoint.interval_frames=0",
    )
    validate(cfg)
    mujoco_video_env(cfg.env, seed=0).close()  # skips where MuJoCo cannot render
    trainer = trainer_class(cfg.algo.name)(cfg, tmp_path)
    result = trainer.train()
    videos = sorted((tmp_path / "videos").glob("eval_*.mp4"), key=lambda p: int(p.stem.split("_")[1]))
    assert len(videos) >= 2 and videos[-1].stem == f"eval_{result['frames']}"
    frames, _ = read_mp4(videos[-1])
    # two episodes of at most 8 steps, each with its reset frame
    assert 4 <= len(frames) <= 18 and frames.shape[1:] == (480, 480, 3)


@pytest.mark.parametrize("value", ["yes", 1, None])
def test_eval_video_must_be_a_bool(value):
    cfg = compose_cfg()
    cfg.eval.video = value
    with pytest.raises(ConfigError) as error:
        check_video(cfg)
    assert str(error.value) == f"eval.video = {value!r}: must be true or false"


def test_missing_imageio_ffmpeg_names_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    cfg = compose_cfg("eval.video=true")
    with pytest.raises(ConfigError) as error:
        validate(cfg)
    message = str(error.value)
    assert message.startswith("eval.video = True: ") and "pip install imageio imageio-ffmpeg" in message
    assert "\n" not in message


def test_an_env_that_cannot_render_is_refused_before_training(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)  # classic control renders with pygame
    with pytest.raises(ConfigError) as error:
        validate(compose_cfg("eval.video=true"))
    message = str(error.value)
    assert message.startswith("eval.video = True: CartPole-v1 cannot render: ") and "pygame" in message
    assert "\n" not in message

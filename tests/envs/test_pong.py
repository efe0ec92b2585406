"""Tests of the Karpathy-style Pong env (real ALE envs, no mocks)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Categorical
from torchrl.envs import Compose, GymEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs, step_mdp

from benchmarks.ale_reference import make_pong_base_env
from pg_modules.envs.pong import ActionSubset, FrameDifference, KarpathyPreprocess, make_pong_env

ale_py = pytest.importorskip("ale_py")
gym.register_envs(ale_py)

# short episodes (10 agent steps at frameskip 4) so that resets happen cheaply
SHORT = 40


def karpathy_prepro(I: np.ndarray) -> np.ndarray:  # noqa: E741 (the blog post's names, verbatim)
    """The blog post's ``prepro`` (without the final ravel), on one 210x160x3 frame."""
    I = I[35:195]  # noqa: E741
    I = I[::2, ::2, 0].copy()  # noqa: E741
    I[I == 144] = 0
    I[I == 109] = 0
    I[I != 0] = 1
    return I.astype(np.float32)


def prepro_batch(frames: torch.Tensor) -> torch.Tensor:
    """numpy prepro of ``[..., 210, 160, 3]`` frames -> ``[..., 80, 80]``."""
    flat = frames.reshape(-1, 210, 160, 3).numpy()
    out = np.stack([karpathy_prepro(f) for f in flat])
    return torch.from_numpy(out).reshape(*frames.shape[:-3], 80, 80)


@pytest.fixture(scope="module")
def pong_frames() -> torch.Tensor:
    """Real Pong frames (the ball is in play in the later ones)."""
    env = gym.make("ALE/Pong-v5", repeat_action_probability=0.0)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    frames = [obs]
    for _ in range(80):
        obs, *_ = env.step(int(rng.integers(0, 6)))
        frames.append(obs)
    env.close()
    return torch.from_numpy(np.stack(frames))


@pytest.fixture(scope="module")
def diff_env():
    """Native vector env + Karpathy transforms, keeping the raw pixels and the frames."""
    env = TransformedEnv(
        make_pong_base_env(num_envs=3, seed=0, max_episode_frames=SHORT),
        Compose(
            KarpathyPreprocess(out_keys=["frame"], stacked=True),
            FrameDifference(in_keys=["frame"], out_keys=["diff"]),
        ),
        auto_unwrap=True,
    )
    yield env
    env.close()


@pytest.fixture(scope="module")
def pong_env():
    env = make_pong_env(num_envs=3, seed=0, max_episode_frames=SHORT)
    yield env
    env.close()


# ---------------------------------------------------------------- preprocessing


def test_preprocess_matches_numpy(pong_frames):
    expected = prepro_batch(pong_frames)
    assert (expected.flatten(1).sum(-1) > 16).any(), "no ball in the sample frames"
    out = KarpathyPreprocess()(TensorDict(observation=pong_frames, batch_size=pong_frames.shape[:1]))["observation"]
    assert out.shape == (len(pong_frames), 1, 80, 80)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out[:, 0], expected, rtol=0, atol=0)
    # numpy's lookup (float32, int8) and torch's (bfloat16, which numpy lacks, or frames that are not uint8)
    for dtype in (torch.int8, torch.bfloat16):
        small = KarpathyPreprocess(dtype=dtype)(TensorDict(observation=pong_frames, batch_size=pong_frames.shape[:1]))
        assert small["observation"].dtype == dtype
        torch.testing.assert_close(small["observation"][:, 0].float(), expected, rtol=0, atol=0)
    wide = KarpathyPreprocess()(TensorDict(observation=pong_frames.long(), batch_size=pong_frames.shape[:1]))
    torch.testing.assert_close(wide["observation"][:, 0], expected, rtol=0, atol=0)
    # the frame-stack input layout of the native vector env
    out = KarpathyPreprocess(in_keys=["px"], out_keys=["x"], stacked=True)(
        TensorDict(px=pong_frames.unsqueeze(1), batch_size=pong_frames.shape[:1])
    )["x"]
    torch.testing.assert_close(out[:, 0], expected, rtol=0, atol=0)


def test_preprocess_in_env_and_spec(diff_env):
    spec = diff_env.observation_spec["frame"]
    assert spec.shape == (3, 1, 80, 80) and spec.dtype == torch.float32
    td = diff_env.rollout(12, break_when_any_done=False)
    for root in ((), ("next",)):
        pixels = td[root + ("observation",)]  # uint8 [3, 12, 1, 210, 160, 3]
        frame = td[root + ("frame",)]  # float32 [3, 12, 1, 80, 80]
        torch.testing.assert_close(frame, prepro_batch(pixels), rtol=0, atol=0)


# ---------------------------------------------------------------- frame difference


def _check_differences(td: TensorDict, start=None, first_frame=None) -> None:
    """Checks the frame-difference invariants on a ``[B, T]`` rollout.

    ``start[b]``: first time index checked for sub-env ``b`` (default 0). The
    root entry at ``start[b]`` must be an episode start, unless
    ``first_frame[b]`` (the frame preceding it) is given.
    """
    B, T = td.shape
    frame, nframe = td["frame"], td["next", "frame"]
    diff, ndiff = td["diff"], td["next", "diff"]
    ndone = td["next", "done"].squeeze(-1)
    for b in range(B):
        t0 = 0 if start is None else int(start[b])
        for t in range(t0, T):
            if t == t0 and first_frame is not None and first_frame[b] is not None:
                torch.testing.assert_close(diff[b, t], frame[b, t] - first_frame[b])
            elif t == t0 or bool(ndone[b, t - 1]):
                assert (diff[b, t] == 0).all(), (b, t)  # episode start
            else:
                torch.testing.assert_close(frame[b, t], nframe[b, t - 1])
                torch.testing.assert_close(diff[b, t], frame[b, t] - frame[b, t - 1])
            torch.testing.assert_close(ndiff[b, t], nframe[b, t] - frame[b, t])


def test_frame_difference_auto_reset(diff_env):
    td = diff_env.rollout(25, break_when_any_done=False)
    ndone = td["next", "done"].squeeze(-1)
    # all sub-envs truncate at step 10 and 20 (frameskip 4, 40 frames)
    assert ndone[:, 9].all() and ndone[:, 19].all() and ndone.sum() == 6
    assert td["next", "truncated"].squeeze(-1)[:, 9].all()
    # the root after a done step is the reset observation: zero difference
    assert (td["diff"][:, 10] == 0).all() and (td["diff"][:, 20] == 0).all()
    assert (td["diff"][:, 11] != 0).any()
    _check_differences(td)


def test_frame_difference_staggered_auto_reset(diff_env):
    """Only some sub-envs end: the others keep their differences."""
    td0 = diff_env.rollout(4, break_when_any_done=False)
    # Desynchronise the episodes: restart sub-env 0 inside the vector env,
    # behind TorchRL's back (its first next difference is thus meaningless and
    # not checked). It now truncates 4 steps after sub-envs 1 and 2.
    venv = diff_env.base_env._env
    venv.reset(options={"reset_mask": np.array([True, False, False])})
    td = diff_env.rollout(
        20,
        break_when_any_done=False,
        auto_reset=False,
        tensordict=step_mdp(td0[:, -1]),
    )
    ndone = td["next", "done"].squeeze(-1)
    assert ndone[1:, 5].all() and not ndone[0, 5]
    assert ndone[0, 9] and not ndone[1:, 9].any()
    # sub-env 0 is checked from its first (TorchRL-visible) reset on
    prev = td0["frame"][:, -1]
    _check_differences(td, start=[10, 0, 0], first_frame=[None, prev[1], prev[2]])
    # the difference of the partially reset step is zero only where reset
    assert (td["diff"][1:, 6] == 0).all() and (td["diff"][0, 6] != 0).any()
    assert (td["diff"][0, 10] == 0).all() and (td["diff"][1:, 10] != 0).any()


def test_full_reset_after_partial_done(diff_env):
    """An explicit ``reset()`` right after a step where only some sub-envs were
    done resets all of them (torchrl's VecGymEnvTransform alone does not)."""
    td0 = diff_env.rollout(4, break_when_any_done=False)
    diff_env.base_env._env.reset(options={"reset_mask": np.array([True, False, False])})
    td = diff_env.rollout(6, break_when_any_done=False, auto_reset=False, tensordict=step_mdp(td0[:, -1]))
    assert td["next", "done"][:, -1].squeeze(-1).tolist() == [False, True, True]
    r = diff_env.reset()
    # Pong's first frame does not depend on the seed: all sub-envs show it
    assert (r["observation"] == r["observation"][:1]).all()
    assert not (r["observation"][0] == td["next", "observation"][0, -1]).all()
    assert (r["diff"] == 0).all()
    _check_differences(diff_env.rollout(3, auto_reset=False, tensordict=r))


def test_frame_difference_partial_reset_mask():
    """The ``_reset`` mask path of TorchRL on a batched env (SerialEnv of gym envs)."""
    env = TransformedEnv(
        SerialEnv(2, lambda: GymEnv("ALE/Pong-v5", repeat_action_probability=0.0)),
        Compose(
            KarpathyPreprocess(out_keys=["frame"]),  # in_keys: "pixels" (auto)
            FrameDifference(in_keys=["frame"], out_keys=["diff"]),
        ),
    )
    assert env.observation_spec["frame"].shape == (2, 1, 80, 80)
    assert env.transform[0].in_keys == ["pixels"]
    env.set_seed(0)
    td = env.reset()
    assert (td["diff"] == 0).all()
    for _ in range(8):
        td = env.rand_step(td)
        last_diff = td["next", "diff"].clone()
        td = step_mdp(td)
    assert (last_diff[0] != 0).any() and (last_diff[1] != 0).any()
    td["_reset"] = torch.tensor([[False], [True]])
    td = env.reset(td)
    assert (td["diff"][1] == 0).all()  # reset sub-env: zero difference
    torch.testing.assert_close(td["diff"][0], last_diff[0])  # untouched sub-env
    prev_frame = td["frame"].clone()
    td = env.rand_step(td)
    torch.testing.assert_close(td["next", "diff"], td["next", "frame"] - prev_frame)
    env.close()


def test_frame_difference_true_final_frame_gymnasium_backend():
    """With the gymnasium backend, the done step carries the true final frame."""
    env = TransformedEnv(
        make_pong_base_env(num_envs=2, seed=0, max_episode_frames=SHORT, backend="gymnasium"),
        Compose(
            KarpathyPreprocess(out_keys=["frame"]),
            FrameDifference(in_keys=["frame"], out_keys=["diff"]),
        ),
        auto_unwrap=True,
    )
    td = env.rollout(12, break_when_any_done=False)
    env.close()
    assert td["next", "done"][:, 9].all()
    _check_differences(td)
    # real difference at the done step, then zeros at the reset observation
    assert (td["next", "diff"][:, 9] != 0).flatten(1).any(-1).all()
    assert (td["diff"][:, 10] == 0).all()


def test_native_final_frame_is_stale(diff_env):
    """Documents an ALE vector env quirk: at a done step, the frame is that of
    the step before (the native env does not render the final frame)."""
    td = diff_env.rollout(10, break_when_any_done=False)
    assert td["next", "done"][:, 9].all()
    torch.testing.assert_close(td["next", "frame"][:, 9], td["frame"][:, 9])
    assert (td["next", "diff"][:, 9] == 0).all()


# ---------------------------------------------------------------- actions


def test_action_subset_spec_and_mapping(pong_env):
    spec = pong_env.action_spec
    assert isinstance(spec, Categorical) and spec.space.n == 2
    assert spec.shape == (3,)
    base_spec = pong_env.base_env.action_spec
    assert base_spec.space.n == 6
    t = ActionSubset((3, 2))
    mapped = t.inv(TensorDict(action=torch.tensor([0, 1, 0]), batch_size=[3]))["action"]
    assert mapped.tolist() == [3, 2, 3]
    td = pong_env.rollout(5)
    assert td["action"].dtype == torch.int64
    assert set(td["action"].unique().tolist()) <= {0, 1}  # the index is kept


def test_base_env_receives_ale_ids(pong_env, diff_env):
    """Stepping index i == stepping the base env with ALE id action_subset[i]
    (``diff_env`` is the same base env, same seed, without the action subset)."""
    pong_env.set_seed(3)
    diff_env.set_seed(3)
    idx = torch.tensor([[1, 0, 1], [1, 1, 0], [0, 1, 0], [0, 0, 1]] * 3)
    ale_ids = torch.tensor([3, 2])[idx]
    td, tdb = pong_env.reset(), diff_env.reset()
    for t in range(len(idx)):  # crosses the auto-reset at step 10
        td["action"], tdb["action"] = idx[t], ale_ids[t]
        td, td_ = pong_env.step_and_maybe_reset(td)
        tdb, tdb_ = diff_env.step_and_maybe_reset(tdb)
        torch.testing.assert_close(td["next", "observation"].float(), tdb["next", "diff"])
        torch.testing.assert_close(td["next", "reward"], tdb["next", "reward"])
        assert (td["action"] == idx[t]).all()  # the policy's index is kept
        td, tdb = td_, tdb_


# ---------------------------------------------------------------- batched env


def test_shapes_and_specs(pong_env):
    check_env_specs(pong_env)
    td = pong_env.rollout(12, break_when_any_done=False)
    assert td.batch_size == (3, 12)
    assert td["observation"].shape == (3, 12, 1, 80, 80)
    assert td["observation"].dtype == torch.int8  # values -1, 0, 1: a quarter of float32's memory
    assert set(td["observation"].unique().tolist()) <= {-1, 0, 1}
    assert td["next", "reward"].shape == (3, 12, 1)
    assert td["next", "reward"].dtype == torch.float32
    for key in ("done", "terminated", "truncated"):
        assert td["next", key].shape == (3, 12, 1) and td["next", key].dtype == torch.bool
    assert td["next", "step_count"][:, 9].squeeze(-1).tolist() == [10] * 3
    assert td["step_count"][:, 10].squeeze(-1).tolist() == [0] * 3
    assert "episode_reward" in td["next"].keys()
    # no raw pixels nor ALE info in the output
    assert all(v.dtype != torch.uint8 for v in td.values(include_nested=True, leaves_only=True))
    assert "lives" not in td.keys() and "env_id" not in td.keys()
    assert set(td["observation"].unique().tolist()) <= {-1.0, 0.0, 1.0}


def _rollout_fixed_actions(env, steps=15):
    actions = torch.randint(0, 2, (steps, env.batch_size[0]), generator=torch.Generator().manual_seed(0))
    td = env.reset()
    out = []
    for t in range(steps):  # crosses an auto-reset at step 10
        td["action"] = actions[t]
        td, td_next = env.step_and_maybe_reset(td)
        out.append(td)
        td = td_next
    return torch.stack(out, 1)


def test_seeding_determinism(pong_env):
    fresh = make_pong_env(num_envs=3, seed=7, max_episode_frames=SHORT)
    a = _rollout_fixed_actions(fresh)
    fresh.close()
    pong_env.set_seed(7)  # same state as a freshly built env with seed 7
    b = _rollout_fixed_actions(pong_env)
    assert a["next", "done"].any()
    assert (a == b).all()
    pong_env.set_seed(8)
    c = _rollout_fixed_actions(pong_env)
    assert not torch.equal(a["next", "observation"], c["next", "observation"])

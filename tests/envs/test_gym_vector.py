"""GymVectorEnv: specs, exactness against TorchRL's GymWrapper, autoreset semantics, seeding,
and episode bookkeeping inside TorchRL's Collector (real gymnasium / MuJoCo envs, no mocks)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import Compose, DoubleToFloat, EnvBase, GymWrapper, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from pg_modules.app.builders.envs import make_env
from pg_modules.envs import CartPoleMaskedReset, GymVectorEnv, make_vector_env
from pg_modules.envs.gym_vector import SCALAR_PHYSICS_MAX_ENVS

ENV_IDS = ["CartPole-v1", "Pendulum-v1", "InvertedPendulum-v5"]
ENV_KEYS = [
    "observation",
    "episode_reward",
    "step_count",
    "done",
    "terminated",
    "truncated",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
    ("next", "episode_reward"),
    ("next", "step_count"),
]


def cfg(env_id, num_envs=4, **kw):
    return OmegaConf.create({"backend": "gym", "id": env_id, "num_envs": num_envs, "max_episode_steps": None, **kw})


def step_loop(env: EnvBase, actions, *, generic: bool = False) -> TensorDict:
    """``actions`` through ``step_and_maybe_reset`` (the collectors' loop), stacked along dim 1."""
    td = env.reset()
    out = []
    for action in actions:
        td.set("action", action.clone())
        if generic:  # TorchRL's own step + step_mdp + maybe_reset
            data, td = EnvBase._step_and_maybe_reset(env, td)
        else:
            data, td = env.step_and_maybe_reset(td)
        out.append(data.clone())
    return torch.stack(out, 1)


def gym_wrapper_disabled(env_id, num_envs, seed):
    """Stock GymWrapper over a SyncVectorEnv with autoreset disabled (TorchRL resets it by mask)."""
    venv = gym.vector.SyncVectorEnv([lambda: gym.make(env_id)] * num_envs, autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    env = GymWrapper(venv, categorical_action_encoding=True)
    transforms = [RewardSum(), StepCounter()]
    if env.observation_spec["observation"].dtype == torch.float64:
        transforms.insert(0, DoubleToFloat())
    env = TransformedEnv(env, Compose(*transforms))
    env.set_seed(seed)
    return env


# ---------------------------------------------------------------- specs


@pytest.mark.parametrize(
    "env_id,vectorization",
    [("CartPole-v1", "vector_entry_point"), ("CartPole-v1", "sync"), ("Pendulum-v1", "auto"), ("InvertedPendulum-v5", "auto")],
)
def test_specs(env_id, vectorization):
    env = make_env(cfg(env_id, 3, vectorization=vectorization), seed=0)
    assert isinstance(env, GymVectorEnv)
    check_env_specs(env)
    assert env.batch_size == (3,)
    assert env.observation_spec["observation"].dtype == torch.float32
    if env_id.startswith("CartPole"):
        assert env.action_spec.dtype == torch.int64 and env.action_spec.shape == (3,)
        assert type(env.action_spec).__name__ == "Categorical" and env.action_spec.space.n == 2
    else:
        assert env.action_spec.dtype == torch.float32 and type(env.action_spec).__name__ == "BoundedContinuous"
    # the specs of the stock backend, info-dict entries aside (GymVectorEnv does not read infos)
    ref = make_env(cfg(env_id, 3, backend="gym_wrapper"), seed=0)
    for name in ("full_action_spec", "full_reward_spec", "full_done_spec", "full_state_spec"):
        assert getattr(env, name) == getattr(ref, name), name
    ref_obs = ref.full_observation_spec
    for key, spec in env.full_observation_spec.items():
        assert spec == ref_obs[key], key
    # the unbatched specs the trainer builds its networks from
    assert env.observation_spec_unbatched["observation"].shape == ref.observation_spec_unbatched["observation"].shape


def test_unsupported_space_and_autoreset_mode():
    with pytest.raises(ValueError, match="DISABLED"):
        GymVectorEnv(vector_env=gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1")] * 2))
    with pytest.raises(ValueError, match="vector_entry_point"):
        make_vector_env("Pendulum-v1", 2, vectorization="vector_entry_point")
    with pytest.raises(ValueError, match="vectorization"):
        make_vector_env("Pendulum-v1", 2, vectorization="nope")


# ---------------------------------------------------------------- exactness against GymWrapper


@pytest.mark.parametrize("env_id,steps", [("CartPole-v1", 500), ("Pendulum-v1", 450), ("InvertedPendulum-v5", 250)])
def test_matches_gym_wrapper(env_id, steps):
    """Identical seeds and actions: the same observations, rewards, dones and episode statistics."""
    seed, n = 3, 4
    ref_env = make_env(cfg(env_id, n, backend="gym_wrapper"), seed=seed)
    actions = [ref_env.action_spec.rand() for _ in range(steps)]
    ref = step_loop(ref_env, actions)
    lean = step_loop(make_env(cfg(env_id, n, vectorization="sync"), seed=seed), actions)
    generic = step_loop(make_env(cfg(env_id, n, vectorization="sync"), seed=seed), actions, generic=True)
    disabled = step_loop(gym_wrapper_disabled(env_id, n, seed), actions)
    done = ref["next", "done"].squeeze(-1)
    assert done.any(), "no episode ended: the test would not check resets"
    # GymWrapper (same-step autoreset) resets every sub-env a second time when all end together
    all_done = done.all(0).nonzero().flatten()
    upto = int(all_done[0]) + 1 if len(all_done) else steps
    assert upto > 100
    for key in ENV_KEYS:
        torch.testing.assert_close(lean[key][:, :upto], ref[key][:, :upto], rtol=0, atol=0, msg=str(key))
        torch.testing.assert_close(lean[key], disabled[key], rtol=0, atol=0, msg=str(key))
        torch.testing.assert_close(lean[key], generic[key], rtol=0, atol=0, msg=str(key))


# ---------------------------------------------------------------- autoreset semantics


def test_final_observation_and_reset_observation():
    """("next", "observation") at a done step is the final one; the next root one is a reset one."""
    env = make_env(cfg("CartPole-v1", 6, max_episode_steps=40), seed=1)
    assert isinstance(env._env, CartPoleMaskedReset)
    actions = [env.action_spec.rand() for _ in range(200)]
    td = step_loop(env, actions)
    obs, nobs = td["observation"], td["next", "observation"]
    done = td["next", "done"].squeeze(-1)
    term = td["next", "terminated"].squeeze(-1)
    trunc = td["next", "truncated"].squeeze(-1)
    assert term.any() and trunc.any()
    # terminal observations are past CartPole's thresholds, truncations come at step 40
    x, theta = nobs[..., 0], nobs[..., 2]
    assert ((x.abs() > 2.4) | (theta.abs() > 12 * 2 * np.pi / 360))[term].all()
    assert (td["next", "step_count"].squeeze(-1)[trunc] == 40).all()
    # within an episode the next observation is the following root one; after a done, a reset one
    cont = ~done[:, :-1]
    torch.testing.assert_close(nobs[:, :-1][cont], obs[:, 1:][cont], rtol=0, atol=0)
    restart = done[:, :-1]
    assert (obs[:, 1:][restart].abs() <= 0.05).all()
    assert (td["step_count"][:, 1:][restart] == 0).all() and (td["episode_reward"][:, 1:][restart] == 0).all()
    assert not td["done"].any()  # root done flags are always reset
    # CartPole: one reward per step, so the return is the step count
    torch.testing.assert_close(td["next", "episode_reward"], td["next", "step_count"].float())


@pytest.mark.parametrize("num_envs", [5, SCALAR_PHYSICS_MAX_ENVS + 4])
@pytest.mark.parametrize(
    "kwargs, integrator",
    [({}, "euler"), ({"sutton_barto_reward": True}, "euler"), ({}, "semi-implicit euler")],
)
def test_cartpole_masked_reset_matches_autoreset(kwargs, integrator, num_envs):
    """The masked reset draws exactly the states CartPoleVectorEnv's own autoreset would, and the
    wrapper's own step of the physics gives its states and outputs bit for bit (both integrators,
    both rewards; on Python floats for few sub-envs, on numpy arrays for more)."""
    raw = gym.make_vec("CartPole-v1", num_envs, vectorization_mode="vector_entry_point", **kwargs)
    wrapped = CartPoleMaskedReset(gym.make_vec("CartPole-v1", num_envs, vectorization_mode="vector_entry_point", **kwargs))
    raw.unwrapped.kinematics_integrator = wrapped.unwrapped.kinematics_integrator = integrator
    obs_raw, _ = raw.reset(seed=7)
    obs_w, _ = wrapped.reset(seed=7)
    np.testing.assert_array_equal(obs_raw, obs_w)
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(300):
        action = rng.integers(0, 2, size=num_envs)
        out_raw, out_w = raw.step(action), wrapped.step(action)
        for a, b in zip(out_raw[:4], out_w[:4], strict=True):
            np.testing.assert_array_equal(a, b)
        done = out_w[2] | out_w[3]
        if done.any():
            resets += 1
            obs_w, _ = wrapped.reset(options={"reset_mask": done})
            # the raw env resets them in its next step (ignoring their actions, reward 0)
            obs_raw, reward, *_ = raw.step(rng.integers(0, 2, size=num_envs))
            np.testing.assert_array_equal(obs_w[done], obs_raw[done])
            assert (reward[done] == 0).all()
            # put the two in the same state again: restart all from one seed
            seed = int(rng.integers(1 << 30))
            raw.reset(seed=seed)
            wrapped.reset(seed=seed)
    assert resets > 5


@pytest.mark.parametrize("vectorization", ["vector_entry_point", "sync"])
def test_seeding(vectorization):
    def rollout(seed):
        env = make_env(cfg("CartPole-v1", 4, vectorization=vectorization), seed=seed)
        torch.manual_seed(0)
        return env.rollout(120, break_when_any_done=False)

    a, b, c = rollout(5), rollout(5), rollout(6)
    for key in ENV_KEYS:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    assert not torch.equal(a["observation"], c["observation"])


def test_partial_reset_of_running_sub_envs():
    """A ``_reset`` mask that is not the done mask resets exactly the masked sub-envs."""
    env = make_env(cfg("Pendulum-v1", 3), seed=0)
    td = env.rollout(5, break_when_any_done=False)[:, -1]
    from torchrl.envs.utils import step_mdp

    root = step_mdp(td)
    root.set("_reset", torch.tensor([[False], [True], [False]]))
    out = env.reset(root.clone())
    assert out["step_count"].squeeze(-1).tolist() == [5, 0, 5]
    torch.testing.assert_close(out["observation"][[0, 2]], root["observation"][[0, 2]])
    assert not torch.equal(out["observation"][1], root["observation"][1])
    assert out["episode_reward"][1].item() == 0 and out["episode_reward"][0].item() != 0


# ---------------------------------------------------------------- inside TorchRL's Collector


def _policy():
    """A small softmax policy (TorchRL modules only, so these tests don't depend on our heads)."""
    from tensordict.nn import InteractionType, TensorDictModule
    from torchrl.modules import MLP, ProbabilisticActor

    torch.manual_seed(0)
    return ProbabilisticActor(
        TensorDictModule(MLP(in_features=4, out_features=2, num_cells=[16]), in_keys=["observation"], out_keys=["logits"]),
        in_keys=["logits"],
        out_keys=["action"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
        default_interaction_type=InteractionType.RANDOM,
    )


def _check_episodes(batches: list[TensorDict]) -> list[int]:
    """Episode bookkeeping of ``[N, T]`` batches concatenated in time; returns finished lengths."""
    data = torch.cat(batches, dim=1)
    done = data["next", "done"].squeeze(-1)
    step = data["step_count"].squeeze(-1)
    nstep = data["next", "step_count"].squeeze(-1)
    torch.testing.assert_close(nstep, step + 1)
    torch.testing.assert_close(data["next", "episode_reward"], data["episode_reward"] + data["next", "reward"])
    # counters continue across steps (and batches) and restart after a done
    torch.testing.assert_close(step[:, 1:], torch.where(done[:, :-1], 0, nstep[:, :-1]))
    cont = ~done[:, :-1]
    torch.testing.assert_close(data["next", "observation"][:, :-1][cont], data["observation"][:, 1:][cont])
    lengths = nstep[done].tolist()
    # CartPole: the return is the length; the trainer's formula (root entries) agrees
    torch.testing.assert_close(data["next", "episode_reward"][done].squeeze(-1), nstep[done].float())
    torch.testing.assert_close((data["episode_reward"] + data["next", "reward"])[done].squeeze(-1), nstep[done].float())
    return lengths


def test_collector_frames_per_batch_matches_gym_wrapper():
    policy = _policy()
    out = {}
    for backend in ("gym", "gym_wrapper"):
        env = make_env(cfg("CartPole-v1", 4, backend=backend, vectorization="sync"), seed=11)
        torch.manual_seed(1)
        collector = Collector(env, policy, frames_per_batch=40, total_frames=40 * 30, auto_register_policy_transforms=False)
        collector.set_seed(11)
        out[backend] = [batch.clone() for batch in collector]
        collector.shutdown()
    lengths = _check_episodes(out["gym"])
    assert len(lengths) > 20 and all(1 <= n <= 500 for n in lengths)
    done = torch.cat([b["next", "done"] for b in out["gym_wrapper"]], 1).squeeze(-1)
    assert not done.all(0).any()  # no all-envs-done step: the two paths must agree exactly
    for lean, ref in zip(out["gym"], out["gym_wrapper"], strict=True):
        for key in [*ENV_KEYS, "action", "action_log_prob", ("collector", "traj_ids")]:
            torch.testing.assert_close(lean[key], ref[key], rtol=0, atol=0, msg=str(key))


@pytest.mark.parametrize("vectorization", ["vector_entry_point", "sync"])
def test_collector_trajs_per_batch(vectorization):
    """Whole-episode batches (the REINFORCE trainer's mode): every episode complete and right."""
    env = make_env(cfg("CartPole-v1", 4, vectorization=vectorization, max_episode_steps=60), seed=2)
    collector = Collector(
        env,
        _policy(),
        frames_per_batch=64,
        total_frames=-1,
        trajs_per_batch=6,
        traj_format="cat",
        auto_register_policy_transforms=False,
    )
    batches = []
    for batch in collector:
        batches.append(batch)
        if len(batches) == 4:
            break
    collector.shutdown()
    total = 0
    for batch in batches:
        assert batch.ndim == 1
        done = batch["next", "done"].squeeze(-1)
        assert int(done.sum()) == 6 and bool(done[-1])
        ends = done.nonzero().flatten().tolist()
        start = 0
        for end in ends:
            episode = batch[start : end + 1]
            length = end + 1 - start
            assert episode["step_count"].squeeze(-1).tolist() == list(range(length))
            assert not episode["next", "done"][:-1].any()
            assert episode["next", "episode_reward"][-1].item() == length
            assert (episode["episode_reward"][-1] + episode["next", "reward"][-1]).item() == length
            torch.testing.assert_close(episode["next", "observation"][:-1], episode["observation"][1:])
            assert (episode["observation"][0].abs() <= 0.05).all()
            if episode["next", "truncated"][-1]:
                assert length == 60
            start = end + 1
            total += 1
    assert total == 24


def test_evaluation_rollout_matches_gym_wrapper():
    """The trainer's evaluation loop (env.rollout until all sub-envs are done) gives the same returns."""
    from torchrl.envs import ExplorationType, set_exploration_type

    policy = _policy()
    returns = []
    for backend in ("gym", "gym_wrapper"):
        env = make_env(cfg("CartPole-v1", 5, backend=backend, vectorization="sync"), seed=4)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            rollout = env.rollout(500, policy, break_when_any_done=False, break_when_all_done=True)
        done = rollout["next", "done"].squeeze(-1)
        assert done.any(-1).all()
        first = done.float().argmax(-1, keepdim=True)
        returns.append(rollout["next", "episode_reward"].squeeze(-1).gather(-1, first))
    torch.testing.assert_close(returns[0], returns[1])
    assert (returns[0] >= 1).all()


def test_evaluation_rollout_vector_entry_point():
    """Finished sub-envs are left out by rollout's '_step' mask: the others run on undisturbed."""
    env = make_env(cfg("CartPole-v1", 6, max_episode_steps=50), seed=4)
    torch.manual_seed(0)
    rollout = env.rollout(100, break_when_any_done=False, break_when_all_done=True)
    done = rollout["next", "done"].squeeze(-1)
    first = done.float().argmax(-1)
    assert done.any(-1).all() and rollout.shape[1] == int(first.max()) + 1
    for b in range(6):
        t = int(first[b])
        assert rollout["next", "episode_reward"][b, t].item() == t + 1
        # after its end a sub-env's entries are frozen (TorchRL copies the last step forward)
        assert (rollout["next", "step_count"][b, t:] == t + 1).all()
    with pytest.raises(NotImplementedError, match="_step"):
        td = env.reset()
        td.set("action", env.action_spec.rand())
        td.set("_step", torch.tensor([True, False, True, True, True, True]))
        env.step(td)


def test_deviceless_env_matches_cpu():
    """device=None (no per-step cast in the collector) gives the same data as device="cpu"."""
    a = make_env(cfg("CartPole-v1", 3), seed=0)
    b = make_env(cfg("CartPole-v1", 3), seed=0, device=None)
    assert b.device is None
    check_env_specs(make_env(cfg("CartPole-v1", 3), seed=0, device=None))
    actions = [a.action_spec.rand() for _ in range(80)]
    x, y = step_loop(a, actions), step_loop(b, actions)
    for key in ENV_KEYS:
        torch.testing.assert_close(x[key], y[key], rtol=0, atol=0)


def test_collector_compact_obs_and_fast_settings():
    """The trainer's compact_obs and the fastest collector settings keep episodes right."""
    env = make_env(cfg("CartPole-v1", 4), seed=3, device=None)
    collector = Collector(
        env,
        _policy(),
        frames_per_batch=40,
        total_frames=40 * 20,
        compact_obs=True,
        track_traj_ids=False,
        auto_register_policy_transforms=False,
    )
    batches = [batch.clone() for batch in collector]
    collector.shutdown()
    data = torch.cat(batches, 1)
    assert ("next", "observation") not in data.keys(True)
    done = data["next", "done"].squeeze(-1)
    step = data["step_count"].squeeze(-1)
    torch.testing.assert_close(step[:, 1:], torch.where(done[:, :-1], 0, step[:, :-1] + 1))
    # root entries + the last reward: the episode return (CartPole: its length)
    returns = (data["episode_reward"] + data["next", "reward"])[done].squeeze(-1)
    torch.testing.assert_close(returns, (step[done] + 1).float())
    assert done.sum() > 10


@pytest.mark.parametrize("num_envs", [3, SCALAR_PHYSICS_MAX_ENVS + 1])
@pytest.mark.parametrize("action", [[0, 1, 2], [0, 1, -1], [0, 1], [0.0, 1.0, 1.0], [[0, 1, 1]]])
def test_cartpole_masked_reset_refuses_bad_actions(action, num_envs):
    """Out of {0, 1}, the wrong shape or floats: refused before any state changes (both physics paths)."""
    wrapped = CartPoleMaskedReset(gym.make_vec("CartPole-v1", num_envs, vectorization_mode="vector_entry_point"))
    wrapped.reset(seed=0)
    action = np.asarray(action)
    if num_envs > 3 and action.ndim == 1 and len(action) == 3:  # the same bad values among more sub-envs
        action = np.concatenate([np.zeros(num_envs - 3, dtype=action.dtype), action])
    state, steps = wrapped.unwrapped.state.copy(), wrapped.unwrapped.steps.copy()
    with pytest.raises(ValueError, match=rf"CartPole actions must be {num_envs} integers in \{{0, 1\}}"):
        wrapped.step(action)
    np.testing.assert_array_equal(wrapped.unwrapped.state, state)
    np.testing.assert_array_equal(wrapped.unwrapped.steps, steps)

"""AleVectorEnv (lean TorchRL env over ale_py's native AtariVectorEnv), the atari backend and its
config validation. Real ALE envs, no mocks; small batches and a few hundred steps each."""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import Categorical
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import check_env_specs

from benchmarks.ale_reference import ale_gym_wrapper_env, make_pong_base_env
from benchmarks.ale_reference import make_pong_env as reference_pong_env
from pg_modules.app.builders.envs import BACKENDS, make_env, make_eval_env
from pg_modules.app.config import ConfigError
from pg_modules.app.config.validation import validate
from pg_modules.envs.ale import RAW_FRAMES, AleVectorEnv, make_native_vector_env
from pg_modules.envs.ale_games import ale_game_name, ale_rom_ids
from pg_modules.envs.pong import make_pong_env
from tests.helpers import compose_cfg

ale_py = pytest.importorskip("ale_py")
gym.register_envs(ale_py)

FLAGS = ("done", "terminated", "truncated")


def rollout(env: EnvBase, steps: int, *, seed: int = 0, generic: bool = False) -> TensorDict:
    """``steps`` of ``step_and_maybe_reset`` with uniform random actions drawn from ``seed``
    (the same actions for any env of the same batch size and action count)."""
    n, k = env.batch_size[0], int(env.action_spec.space.n)
    actions = torch.randint(0, k, (steps, n), generator=torch.Generator().manual_seed(seed))
    td, out = env.reset(), []
    for t in range(steps):
        td["action"] = actions[t]
        td, td_next = EnvBase._step_and_maybe_reset(env, td) if generic else env.step_and_maybe_reset(td)
        out.append(td.clone())
        td = td_next
    return torch.stack(out, 1)


def episode_returns(td: TensorDict, end_key: str = "game_over") -> list[list[float]]:
    """Per sub-env, the sum of the rewards of each finished episode (ends at ``("next", end_key)``)."""
    reward, end = td["next", "reward"].squeeze(-1), td["next", end_key].squeeze(-1)
    out = []
    for b in range(td.shape[0]):
        total, returns = 0.0, []
        for t in range(td.shape[1]):
            total += float(reward[b, t])
            if end[b, t]:
                returns.append(total)
                total = 0.0
        out.append(returns)
    return out


# ---------------------------------------------------------------- names


def test_game_names():
    assert ale_game_name("Breakout") == "breakout"
    assert ale_game_name("MontezumaRevenge") == "montezuma_revenge"
    assert ale_game_name("ALE/MsPacman-v5") == "ms_pacman"
    assert ale_game_name("SpaceInvadersNoFrameskip-v4") == "space_invaders"
    assert ale_game_name("tic_tac_toe_3d") == ale_game_name("TicTacToe3D") == "tic_tac_toe_3d"
    # every gymnasium ALE id maps onto its ROM
    ids = [k for k in gym.registry if k.startswith("ALE/") and k.endswith("-v5")]
    assert len(ids) > 100 and all(ale_game_name(k) in ale_rom_ids() for k in ids)
    with pytest.raises(ValueError, match="'Pongg' is not an ALE game: .*get_all_rom_ids") as error:
        ale_game_name("Pongg")
    assert "\n" not in str(error.value)
    with pytest.raises(ValueError, match="not an ALE game"):
        AleVectorEnv("Pongg", 1)


# ---------------------------------------------------------------- specs, shapes, reset


def test_standard_mode_specs_and_shapes():
    env = AleVectorEnv("Breakout", 2, seed=0)
    check_env_specs(env)
    assert env.game == "breakout" and env.action_meanings == ["NOOP", "FIRE", "RIGHT", "LEFT"]
    spec = env.action_spec
    assert isinstance(spec, Categorical) and spec.space.n == 4 and spec.shape == (2,) and spec.dtype == torch.int64
    assert sorted(env.full_done_spec.keys()) == ["done", "game_over", "terminated", "truncated"]
    td = env.reset()
    obs = td["observation"]
    assert obs.shape == (2, 4, 84, 84) and obs.dtype == torch.uint8
    # a reset stacks the first frame behind stack - 1 empty frames (the native env's choice)
    assert (obs[:, :3] == 0).all() and (obs[:, 3] != 0).flatten(1).any(-1).all()
    for key in (*FLAGS, "game_over"):
        assert td[key].shape == (2, 1) and td[key].dtype == torch.bool and not td[key].any()
    assert td["episode_reward"].dtype == torch.float32 and (td["episode_reward"] == 0).all()
    assert td["step_count"].dtype == torch.int64 and (td["step_count"] == 0).all()
    r = env.rollout(6)
    assert r["next", "reward"].shape == (2, 6, 1) and r["next", "reward"].dtype == torch.float32
    assert r["next", "step_count"][:, -1].squeeze(-1).tolist() == [6, 6]
    # the stack slides by one frame per step
    assert torch.equal(r["next", "observation"][:, :, :3], r["observation"][:, :, 1:])
    assert set(r.keys(True, True)) >= {("next", "game_over"), "game_over", ("next", "episode_reward")}
    assert "lives" not in r.keys()  # no ALE info entries
    env.close()


def test_raw_mode_shapes_and_options():
    env = AleVectorEnv.raw("Pong", 2, seed=0, game_over_entry=False)
    check_env_specs(env)
    assert env.observation_spec["observation"].shape == (2, 1, 210, 160, 3)
    assert sorted(env.full_done_spec.keys()) == list(FLAGS)
    td = env.rollout(3)
    assert td["observation"].shape == (2, 3, 1, 210, 160, 3) and td["observation"].dtype == torch.uint8
    env.close()
    env = AleVectorEnv("Pong", 2, stack=2, height=42, width=32, grayscale=False, seed=0)
    assert env.reset()["observation"].shape == (2, 2, 42, 32, 3)
    assert AleVectorEnv("Pong", 1, full_action_space=True).action_spec.space.n == 18
    for bad in ({"stack": 0}, {"frameskip": 0}, {"noop_max": -1}, {"repeat_action_probability": 1.5}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            AleVectorEnv("Pong", 1, **bad)


def test_device_less_env():
    env = AleVectorEnv("Pong", 2, seed=0, device=None)
    assert env.device is None
    td = env.rollout(3)
    assert td["observation"].device.type == "cpu" and td["next", "step_count"][:, -1].squeeze(-1).tolist() == [3, 3]


# ---------------------------------------------------------------- episode semantics


def test_done_at_game_over_without_episodic_life():
    env = AleVectorEnv("Breakout", 2, seed=0)
    td = rollout(env, 500)
    done, over = td["next", "done"], td["next", "game_over"]
    assert over.sum() >= 2  # random play loses a Breakout game in ~200 steps
    assert torch.equal(done, over) and torch.equal(td["next", "terminated"], over)
    assert not td["next", "truncated"].any()
    # episode statistics: totals of whole games, 0 at the root after a game over
    ends = over.squeeze(-1)
    for b, returns in enumerate(episode_returns(td)):
        assert td["next", "episode_reward"][b][ends[b]].squeeze(-1).tolist() == returns
    nxt = ends[:, :-1]
    assert (td["episode_reward"][:, 1:][nxt] == 0).all() and (td["step_count"][:, 1:][nxt] == 0).all()
    steps = td["next", "step_count"].squeeze(-1)
    assert (steps[:, 1:][~nxt] == steps[:, :-1][~nxt] + 1).all()
    # TorchRL semantics: after a game over the root observation is the new game's first frame
    # (a fresh, empty stack); elsewhere it is the last "next" observation
    same = (td["observation"][:, 1:] == td["next", "observation"][:, :-1]).flatten(2).all(-1)
    assert same[~nxt].all() and not same[nxt].any()
    assert (td["observation"][:, 1:][nxt][:, :3] == 0).all()
    env.close()


def test_final_observation_of_the_native_env():
    """Documents the native env: the frame of a done step is not rendered. Raw mode repeats the
    previous frame; the standard mode shifts the stack and repeats its newest frame."""
    env = AleVectorEnv.raw("Pong", 2, seed=0, max_episode_frames=40)
    td = rollout(env, 12)
    assert td["next", "truncated"][:, 9].all()
    assert torch.equal(td["next", "observation"][:, 9], td["observation"][:, 9])
    assert not torch.equal(td["next", "observation"][:, 8], td["observation"][:, 8])
    env = AleVectorEnv("Breakout", 2, seed=0)
    td = rollout(env, 300)
    ends = td["next", "game_over"].squeeze(-1)
    final, before = td["next", "observation"][ends], td["observation"][ends]
    assert len(final) >= 2
    assert torch.equal(final[:, :3], before[:, 1:]) and torch.equal(final[:, 3], before[:, 3])


def test_episodic_life_breakout():
    """Terminated at each lost life, game_over at the end of the game; the game goes on after a
    lost life and the episode statistics run over the whole game."""
    env = AleVectorEnv("Breakout", 2, seed=3, episodic_life=True)
    td = rollout(env, 600, seed=1)
    done, term, over = (td["next", k].squeeze(-1) for k in ("done", "terminated", "game_over"))
    lost = done & ~over
    assert over.sum() >= 2 and lost.sum() >= 8
    assert torch.equal(done, term) and not td["next", "truncated"].any()
    # Breakout has 5 lives: 4 lost lives, then the game over, in each finished game
    for b in range(2):
        ends = over[b].nonzero().squeeze(-1).tolist()
        starts = [-1, *ends[:-1]]
        for s, e in zip(starts, ends, strict=True):
            assert int(lost[b, s + 1 : e].sum()) == 4, (b, s, e)
    # episode_reward: the raw score of the whole game (all lives), step_count: all its steps
    for b, returns in enumerate(episode_returns(td)):
        assert td["next", "episode_reward"][b][over[b]].squeeze(-1).tolist() == returns
    assert sum(sum(r) for r in episode_returns(td)) > 0
    nxt_lost, nxt_over = lost[:, :-1], over[:, :-1]
    steps, nsteps = td["step_count"].squeeze(-1), td["next", "step_count"].squeeze(-1)
    assert torch.equal(steps[:, 1:][nxt_lost], nsteps[:, :-1][nxt_lost])  # no reset at a lost life
    assert (steps[:, 1:][nxt_over] == 0).all() and (td["episode_reward"][:, 1:][nxt_over] == 0).all()
    # the root observation after a lost life is the current frame: the game goes on
    same = (td["observation"][:, 1:] == td["next", "observation"][:, :-1]).flatten(2).all(-1)
    assert same[nxt_lost].all() and not same[nxt_over].any()
    assert not td["game_over"].any() and not td["done"][:, 1:][nxt_lost].any()
    env.close()


def test_episodic_life_matches_lives_of_the_reference_path():
    """Same seeds and actions as the GymWrapper path (whole games, ALE ``lives`` info): identical
    frames, rewards, whole-game statistics; terminated = game over | lives went down (and > 0)."""
    kwargs = dict(seed=5)
    ours = AleVectorEnv("Breakout", 2, episodic_life=True, **kwargs)
    ref = ale_gym_wrapper_env(make_native_vector_env("Breakout", 2), **kwargs)
    a, b = rollout(ours, 300, seed=2), rollout(ref, 300, seed=2)
    for key in ("observation", ("next", "observation"), ("next", "reward"), ("next", "episode_reward"), ("next", "step_count")):
        assert torch.equal(a[key], b[key]), key
    assert torch.equal(a["next", "game_over"], b["next", "done"]) and b["next", "done"].any()
    lives, next_lives = b["lives"], b["next", "lives"]
    lost = (next_lives < lives) & (next_lives > 0) & ~b["next", "done"].squeeze(-1)
    assert lost.any()
    assert torch.equal(a["next", "terminated"].squeeze(-1), b["next", "terminated"].squeeze(-1) | lost)


def test_truncation_at_max_episode_frames():
    env = AleVectorEnv("Pong", 2, seed=0, max_episode_frames=60, episodic_life=True)
    td = rollout(env, 35)
    trunc = td["next", "truncated"].squeeze(-1)
    # 60 emulator frames at frameskip 4: 15 agent steps per game
    assert trunc[:, 14].all() and trunc[:, 29].all() and trunc.sum() == 4
    assert torch.equal(td["next", "done"].squeeze(-1), trunc) and not td["next", "terminated"].any()
    assert torch.equal(td["next", "game_over"].squeeze(-1), trunc)  # a truncated game is over too
    assert td["next", "step_count"][:, 14].squeeze(-1).tolist() == [15, 15]
    assert td["step_count"][:, 15].squeeze(-1).tolist() == [0, 0]


def test_seeding_reproducible():
    kwargs = dict(episodic_life=True, max_episode_frames=400)  # truncations: auto-resets with no-ops
    a = rollout(AleVectorEnv("Breakout", 2, seed=7, **kwargs), 200)
    env = AleVectorEnv("Breakout", 2, **kwargs)
    env.rollout(5)  # unseeded play, then set_seed: the state of a fresh env with seed 7
    env.set_seed(7)
    b = rollout(env, 200)
    assert a["next", "game_over"].sum() >= 2
    assert (a == b).all()
    env.set_seed(8)
    c = rollout(env, 200)
    assert not torch.equal(a["next", "observation"], c["next", "observation"])


# ---------------------------------------------------------------- TorchRL paths


def test_generic_path_equals_fused_path():
    kwargs = dict(seed=1, episodic_life=True, max_episode_frames=600)
    a = rollout(AleVectorEnv("Breakout", 2, **kwargs), 250)
    b = rollout(AleVectorEnv("Breakout", 2, **kwargs), 250, generic=True)
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    assert (a == b).all()
    assert a["next", "done"].sum() > a["next", "game_over"].sum() > 0 and a["next", "truncated"].any()


def test_partial_step_rollout_until_all_done():
    """``rollout(break_when_all_done=True)`` (the trainer's evaluation): finished sub-envs are left
    out; the next rollout starts new games everywhere."""
    env = AleVectorEnv("Breakout", 3, seed=5)
    td = env.rollout(3000, break_when_any_done=False, break_when_all_done=True)
    done = td["next", "done"].squeeze(-1)
    assert done.any(-1).all() and done[:, -1].all()
    first = done.float().argmax(-1)
    for b in range(3):  # the first episode's total, and the finished sub-envs then stand still
        f = int(first[b])
        assert td["next", "episode_reward"][b, f].item() == td["next", "reward"][b, : f + 1].sum().item()
        assert (td["next", "reward"][b, f + 1 :] == 0).all() and done[b, f:].all()
    again = env.rollout(20, break_when_any_done=False)
    assert again["step_count"][:, 0].squeeze(-1).tolist() == [0, 0, 0]
    assert again["next", "step_count"][:, -1].squeeze(-1).tolist() == [20, 20, 20]


def test_collector():
    env = AleVectorEnv("Breakout", 4, seed=0, episodic_life=True)
    collector = Collector(env, None, frames_per_batch=600, total_frames=1200)
    batches = [batch.clone() for batch in collector]
    collector.shutdown()
    assert len(batches) == 2 and batches[0].shape == (4, 150)
    data = torch.cat(batches, 1)
    assert data["observation"].shape == (4, 300, 4, 84, 84)
    assert data["next", "game_over"].any() and (data["next", "done"].sum() > data["next", "game_over"].sum())
    over = data["next", "game_over"].squeeze(-1)
    for b, returns in enumerate(episode_returns(data)):
        assert data["next", "episode_reward"][b][over[b]].squeeze(-1).tolist()[1:] == returns[1:]
    env.close()


# ---------------------------------------------------------------- against the reference backends


def test_raw_mode_equals_gym_wrapper_path():
    """Raw mode: exactly the data of the previous GymWrapper path over the same native env."""
    kwargs = dict(num_envs=2, seed=2, max_episode_frames=40)  # all sub-envs truncate together
    a = rollout(make_pong_base_env(**kwargs), 25)
    b = rollout(make_pong_base_env(backend="ale_vector_gym_wrapper", **kwargs), 25)
    assert a["next", "done"].sum() == 4
    for key in ("observation", ("next", "observation"), ("next", "reward"), *FLAGS, *(("next", k) for k in FLAGS)):
        assert torch.equal(a[key], b[key]), key
    # the full Karpathy pipeline: same output keys, same data
    a = rollout(make_pong_env(**kwargs), 25)
    b = rollout(reference_pong_env(backend="ale_vector_gym_wrapper", **kwargs), 25)
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    assert (a == b).all()


def test_standard_mode_equals_gym_wrapper_path():
    a = rollout(AleVectorEnv("Breakout", 2, game_over_entry=False, seed=4, max_episode_frames=1000), 400)
    b = rollout(ale_gym_wrapper_env(make_native_vector_env("Breakout", 2, max_episode_frames=1000), seed=4), 400)
    assert a["next", "done"].sum() >= 3
    keys = set(a.keys(True, True))
    assert keys < set(b.keys(True, True))  # + the ALE info entries
    for key in keys:
        assert torch.equal(a[key], b[key]), key


@pytest.mark.parametrize("game", ["Pong", "Breakout"])
def test_raw_mode_equals_gymnasium(game):
    """Raw mode vs ``gymnasium.make("ALE/<game>-v5")`` without sticky actions: the same frames,
    rewards and episode ends, except the final frame (not rendered by the native env)."""
    pong = game == "Pong"
    kwargs = dict(
        env_id=f"ALE/{game}-v5", num_envs=1, seed=0, repeat_action_probability=0.0, max_episode_frames=400 if pong else 108_000
    )
    steps = 130 if pong else 260
    a = rollout(make_pong_base_env(**kwargs), steps)
    b = rollout(make_pong_base_env(backend="gymnasium", **kwargs), steps)
    done = a["next", "done"].squeeze(-1)
    assert done.any()
    for key in (("next", "reward"), *(("next", k) for k in FLAGS)):
        assert torch.equal(a[key], b[key]), key
    assert torch.equal(a["observation"][:, :, 0], b["observation"])
    assert torch.equal(a["next", "observation"][:, :, 0][~done], b["next", "observation"][~done])
    assert torch.equal(a["next", "observation"][done], a["observation"][done])  # the stale final frame
    if pong:  # the time limit
        assert torch.equal(a["next", "truncated"], done.unsqueeze(-1))
    else:
        assert a["next", "terminated"].any()


def test_make_pong_env_keys_unchanged():
    env = make_pong_env(num_envs=2, seed=0)
    assert isinstance(env, TransformedEnv) and isinstance(env.base_env, AleVectorEnv)
    td = env.rollout(3)
    assert set(td.keys(True, True)) == {
        "observation",
        "action",
        "done",
        "terminated",
        "truncated",
        "episode_reward",
        "step_count",
        *(("next", k) for k in ("observation", "reward", "done", "terminated", "truncated", "episode_reward", "step_count")),
    }


# ---------------------------------------------------------------- factory and config


def test_factory_atari():
    assert "atari" in BACKENDS
    cfg = compose_cfg("env=atari").env
    assert cfg.game == "Pong" and cfg.episodic_life and cfg.reward_clipping
    cfg.game = "Breakout"
    train = make_env(cfg, seed=0, num_envs=2)
    assert isinstance(train, AleVectorEnv) and train.game == "breakout" and train.episodic_life
    assert train.reset()["observation"].shape == (2, 4, 84, 84)
    evaluation = make_eval_env(cfg, train, seed=1, num_envs=3)
    assert evaluation.batch_size == (3,) and not evaluation.episodic_life
    minimal = make_env(OmegaConf.create({"backend": "atari", "id": "ALE/MontezumaRevenge-v5", "num_envs": 1}))
    assert minimal.game == "montezuma_revenge" and not minimal.episodic_life
    raw = make_env(OmegaConf.create({"backend": "atari", "game": "Pong", "num_envs": 1, **RAW_FRAMES}))
    assert raw.observation_spec["observation"].shape == (1, 1, 210, 160, 3)
    with pytest.raises(ValueError, match="^env.game = 'Pongg': is not an ALE game"):
        make_env(OmegaConf.create({"backend": "atari", "game": "Pongg", "num_envs": 1}))
    with pytest.raises(ValueError, match="^env.game = 'Pong': env.id = 'ALE/Breakout-v5' names another game"):
        make_env(OmegaConf.create({"backend": "atari", "game": "Pong", "id": "ALE/Breakout-v5", "num_envs": 1}))
    with pytest.raises(ValueError, match="env.normalize_rewards"):
        make_env(OmegaConf.create({"backend": "atari", "game": "Pong", "num_envs": 1, "normalize_rewards": True}))


def test_atari_config_selects_game_and_validates():
    cfg = compose_cfg("env=atari", "env.game=Breakout")
    validate(cfg)
    assert cfg.env.backend == "atari" and make_env(cfg.env, seed=0, num_envs=1).game == "breakout"
    validate(compose_cfg("env=atari", "env.game=MontezumaRevenge"))
    # algo=ppo env=pong: env=pong's id and env=atari's settings (conf/tuned/ppo_pong.yaml)
    cfg = compose_cfg("algo=ppo", "env=pong")
    validate(cfg)
    assert cfg.env.backend == "atari" and make_env(cfg.env, seed=0, num_envs=1).game == "pong"
    cases = {
        "env.game=Pongg": r"env.game = 'Pongg': is not an ALE game: .*get_all_rom_ids\(\)\)\"",
        "env.stack=0": r"env.stack = 0: must be an integer >= 1",
        "env.frameskip=0": r"env.frameskip = 0: must be an integer >= 1",
        "env.noop_max=-1": r"env.noop_max = -1: must be an integer >= 0",
        "env.repeat_action_probability=1.5": r"env.repeat_action_probability = 1.5: must be a number in \[0.0, 1.0\]",
        "env.episodic_life=2": "env.episodic_life = 2: must be true or false",
        "env.max_episode_frames=0": "env.max_episode_frames = 0: must be an integer >= 1",
    }
    for override, message in cases.items():
        with pytest.raises(ConfigError, match=f"^{message}$"):
            validate(compose_cfg("env=atari", override))

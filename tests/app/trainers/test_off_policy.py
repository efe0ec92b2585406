"""algo=ddpg end to end: the off-policy trainer's buffer, updates, targets, checkpoints, resume, configs, learning."""

import numpy as np
import pytest
import torch

from pg_modules.app.config import ConfigError
from pg_modules.app.config.validation import validate
from pg_modules.app.trainers import OffPolicyTrainer, OnPolicyTrainer, trainer_class
from pg_modules.app.trainers.checkpoint import load_checkpoint
from pg_modules.app.trainers.replay_buffer import BUFFER_DIR
from pg_modules.modules import GaussianExplorationSampler
from tests.helpers import compose_cfg, run_cli

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

TINY = [
    "algo=ddpg",
    "env=pendulum",
    "total_frames=300",
    "algo.init_random_frames=100",
    "algo.learning_starts=100",
    "algo.batch_size=32",
    "algo.buffer_size=1000",
    "logger.interval_frames=50",
    "network.hidden=[32]",
    "eval.interval_frames=150",
    "eval.episodes=2",
    "eval.max_steps=50",
    "checkpoint.interval_frames=150",
    "logger.progress_bar=false",
]


def scalars(run_dir, name):
    return np.loadtxt(run_dir / "logs" / "scalars" / f"{name}.csv", delimiter=",", ndmin=2)


def test_ddpg_smoke_writes_logs_checkpoint_and_buffer(tmp_path):
    result = run_cli(*TINY, f"hydra.run.dir={tmp_path}")
    assert result.returncode == 0, result.stderr[-3000:]
    state = load_checkpoint(tmp_path)
    assert state["frames"] == 300 and state["updates"] == 200  # one per frame after the first 100
    assert state["config"]["algo"]["name"] == "ddpg" and state["replay_buffer"]["transitions"] == 300
    assert (tmp_path / BUFFER_DIR).is_dir() and not list(tmp_path.glob(f".{BUFFER_DIR}-*"))
    for name in (
        "loss_actor",
        "loss_value",
        "pred_value_max",
        "target_value_max",
        "grad_norm",
        "lr",
        "fps",
        "noise_sigma",
        "buffer_size",
        "episode_reward",
        "wall_time",
    ):
        assert len(scalars(tmp_path, f"train/{name}")) >= 1, name
    rows = scalars(tmp_path, "train/loss_value")[:, 0]
    assert rows[-1] == 300 and np.all(np.diff(rows[:-1]) >= 50)  # a row every logger.interval_frames, and the last frame
    evals = scalars(tmp_path, "eval/reward_mean")
    assert len(evals) == 2 and evals[-1, 0] == 300
    assert (tmp_path / "learning_curve.png").stat().st_size > 0


def test_trainer_dispatch_and_one_line_refusal_of_discrete_envs(tmp_path):
    assert trainer_class("ddpg") is OffPolicyTrainer and trainer_class("a2c") is OnPolicyTrainer
    for env in ("cartpole", "pong"):
        result = run_cli("algo=ddpg", f"env={env}", f"hydra.run.dir={tmp_path / env}")
        assert result.returncode == 2
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert lines == [f"config error: algo.name = 'ddpg': DPG needs a continuous action space; env={env} has discrete actions"]
        assert not (tmp_path / env / "logs").exists()


@pytest.mark.parametrize("env", ["pendulum", "inverted_pendulum", "hopper", "halfcheetah"])
def test_ddpg_recipes_compose_validate_and_run(tmp_path, env):
    cfg = compose_cfg("algo=ddpg", f"env={env}")
    validate(cfg)
    assert cfg.env.num_envs == 1 and cfg.optim.name == "adam" and cfg.network.activation == "relu"
    if env == "pendulum":  # rl-zoo's recipe
        assert (cfg.algo.gamma, cfg.algo.buffer_size, cfg.algo.init_random_frames, cfg.optim.lr) == (0.98, 200_000, 10_000, 1e-3)
        assert list(cfg.network.hidden) == [400, 300] and cfg.total_frames == 20_000
    if env == "halfcheetah":  # CleanRL's
        assert (cfg.algo.batch_size, cfg.algo.tau, cfg.algo.noise_sigma, cfg.algo.buffer_size) == (256, 0.005, 0.1, 1_000_000)
        assert (cfg.algo.init_random_frames, cfg.optim.lr, list(cfg.network.hidden)) == (25_000, 3e-4, [256, 256])
    small = [
        "total_frames=40",
        "algo.init_random_frames=20",
        "algo.learning_starts=20",
        "algo.batch_size=8",
        "network.hidden=[16]",
        "eval.interval_frames=0",
        "eval.episodes=1",
        "eval.max_steps=10",
        "logger.progress_bar=false",
    ]
    result = OffPolicyTrainer(compose_cfg("algo=ddpg", f"env={env}", *small), tmp_path).train()
    assert result["frames"] == 40 and result["updates"] == 20 and np.isfinite(result["eval_reward"])


@pytest.mark.parametrize(
    "overrides, field",
    [
        (["algo.tau=0"], "algo.tau"),
        (["algo.batch_size=0"], "algo.batch_size"),
        (["algo.buffer_storage=cloud"], "algo.buffer_storage"),
        (["algo.learning_starts=300000"], "algo.learning_starts"),
        (["algo.updates_per_frame=0"], "algo.updates_per_frame"),
        (["algo.noise=uniform"], "algo.noise"),
        (["algo.noise_sigma=-1"], "algo.noise_sigma"),
        (["algo.loss_function=huber"], "algo.loss_function"),
        (["algo.save_buffer=maybe"], "algo.save_buffer"),
        (["algo.actor_lr=0"], "algo.actor_lr"),
        (["algo.noise=ou", "algo.noise_sigma_end=0.5"], "algo.noise_sigma_end"),
        (["network.shared_trunk=true"], "network.shared_trunk"),
        (["collector.mode=episodes"], "collector.mode"),
        (["algo.gamma=2"], "algo.gamma"),
    ],
)
def test_bad_ddpg_values_name_the_field(overrides, field):
    with pytest.raises(ConfigError) as error:
        validate(compose_cfg("algo=ddpg", "env=pendulum", *overrides))
    assert str(error.value).startswith(f"{field} = ")


@pytest.mark.parametrize("ratio, expected", [(0.5, 100), (2.0, 400)])
def test_updates_per_frame_and_target_updates_every_step(tmp_path, ratio, expected):
    trainer = OffPolicyTrainer(
        compose_cfg(
            *TINY,
            f"algo.updates_per_frame={ratio}",
            "checkpoint.interval_frames=0",
            "algo.save_buffer=false",
            "eval.interval_frames=0",
        ),
        tmp_path,
    )
    initial = trainer.loss.target_value_network_params.clone()
    result = trainer.train()
    assert result["updates"] == expected
    steps = {int(state["step"]) for state in trainer.optimizer.state.values()}
    assert steps == {expected}
    # the targets moved (Polyak, tau 0.005 per update) and still lag the trained critic
    for key, value in trainer.loss.target_value_network_params.items(True, True):
        live = trainer.loss.value_network_params.get(key)
        assert not torch.equal(value, initial.get(key)) and not torch.equal(value, live.detach())


def _steps(trainer, params) -> set[int]:
    return {int(trainer.optimizer.state[p]["step"]) for p in params.values(True, True) if p.requires_grad}


def test_policy_frequency_steps_the_actor_every_kth_update_and_resumes_its_turn(tmp_path):
    # CleanRL's order (tests/app/trainers/test_parity.py checks the weights): a critic step per update,
    # the actor every 2nd; 199 updates, then a resume for 101 more continues the count (200-300:
    # 51 actor steps; a count restarted at 1 would give 50)
    overrides = (*TINY, "algo.policy_frequency=2", "algo.learning_starts=101", "eval.interval_frames=0")
    first = OffPolicyTrainer(compose_cfg(*overrides), tmp_path / "first")
    assert first.train()["updates"] == 199
    assert _steps(first, first.loss.value_network_params) == {199}
    assert _steps(first, first.loss.actor_network_params) == {99}
    assert len(scalars(tmp_path / "first", "train/loss_actor")) >= 1
    resumed = OffPolicyTrainer(compose_cfg(*overrides, "total_frames=401", f"resume={tmp_path / 'first'}"), tmp_path / "second")
    assert resumed.train()["updates"] == 300
    assert _steps(resumed, resumed.loss.value_network_params) == {300}
    assert _steps(resumed, resumed.loss.actor_network_params) == {150}


def test_collector_takes_uniform_random_then_noisy_policy_actions(tmp_path):
    trainer = OffPolicyTrainer(compose_cfg(*TINY, "algo.noise_sigma=0.0"), tmp_path)  # noise 0: a' = mu(s)
    assert isinstance(trainer.collection_policy, GaussianExplorationSampler)
    batches = []
    try:
        for batch in trainer.collector:
            batches.append(batch.clone())
            if len(batches) == 200:
                break
    finally:
        trainer.collector.shutdown()
    actions = torch.cat([b["action"].reshape(-1) for b in batches])
    random, policy = actions[:100], actions[100:]
    assert random.abs().max() > 1.5 and random.std() > 0.8  # uniform on Pendulum's [-2, 2]
    with torch.no_grad():
        expected = torch.cat([trainer.actor(b.reshape(-1).select("observation"))["action"] for b in batches[100:]]).reshape(-1)
    torch.testing.assert_close(policy, expected)


def test_resume_with_the_saved_buffer_goes_on_updating(tmp_path):
    first = tmp_path / "first"
    OffPolicyTrainer(compose_cfg(*TINY, "algo.noise_sigma_end=0.02", "algo.noise_annealing_frames=300"), first).train()
    before = load_checkpoint(first)
    resumed = OffPolicyTrainer(
        compose_cfg(*TINY, "total_frames=400", "algo.noise_sigma_end=0.02", "algo.noise_annealing_frames=300", f"resume={first}"),
        tmp_path / "second",
    )
    assert len(resumed.buffer) == 300 and resumed.buffer.write_count == 300
    assert float(resumed.noise.sigma) == pytest.approx(0.02, rel=1e-4)  # annealed, restored
    assert resumed.collector.init_random_frames == 0  # the random start is not repeated
    for key, value in before["loss"].items():
        torch.testing.assert_close(resumed.loss.state_dict()[key], value)
    result = resumed.train()
    assert result["frames"] == 400 and result["updates"] == before["updates"] + 100  # at once, one per frame
    assert load_checkpoint(tmp_path / "second")["replay_buffer"]["transitions"] == 400


def test_resume_without_a_saved_buffer_refills_it_first(tmp_path):
    first = tmp_path / "first"
    OffPolicyTrainer(compose_cfg(*TINY, "algo.save_buffer=false"), first).train()
    assert not (first / BUFFER_DIR).exists()
    resumed = OffPolicyTrainer(
        compose_cfg(*TINY, "total_frames=450", "algo.save_buffer=false", f"resume={first}"), tmp_path / "second"
    )
    assert len(resumed.buffer) == 0
    result = resumed.train()
    assert result["updates"] == 200 + 50  # 100 frames refill the buffer to learning_starts, then 50 updates


def test_memory_mapped_buffer_on_disk(tmp_path):
    storage = tmp_path / "storage"
    trainer = OffPolicyTrainer(compose_cfg(*TINY, "algo.buffer_storage=disk", f"algo.buffer_dir={storage}"), tmp_path / "run")
    result = trainer.train()
    assert result["updates"] == 200 and any(storage.rglob("*.memmap"))
    resumed = OffPolicyTrainer(
        compose_cfg(
            *TINY,
            "algo.buffer_storage=disk",
            f"algo.buffer_dir={tmp_path / 'storage2'}",
            "total_frames=350",
            f"resume={tmp_path / 'run'}",
        ),
        tmp_path / "run2",
    )
    assert len(resumed.buffer) == 300
    torch.testing.assert_close(resumed.buffer.storage[:300]["observation"], trainer.buffer.storage[:300]["observation"])
    resumed.collector.shutdown()


def test_evaluation_is_deterministic_and_noise_free(tmp_path):
    from pg_modules.app.builders.envs import make_eval_env
    from pg_modules.app.trainers.evaluation import evaluate

    trainer = OffPolicyTrainer(compose_cfg(*TINY, "algo.noise_sigma=1.0"), tmp_path)
    trainer.collector.shutdown()
    returns = []
    for _ in range(2):
        env = make_eval_env(trainer.cfg.env, trainer.env, seed=5, num_envs=2)
        returns.append(evaluate(env, trainer.actor, 60))
        env.close()
    assert torch.equal(returns[0], returns[1])


def test_non_finite_loss_stops_cleanly(tmp_path):
    from pg_modules.app.trainers import TrainingDiverged

    trainer = OffPolicyTrainer(compose_cfg(*TINY, "algo.learning_starts=10"), tmp_path)
    with torch.no_grad():
        for p in trainer.loss.value_network_params.values(True, True):
            p.fill_(float("nan"))
    with pytest.raises(TrainingDiverged, match="non-finite loss"):
        trainer.train()


@pytest.mark.slow  # a learning run, ~35 s: .ci/run runs -m slow
def test_pendulum_reward_rises(tmp_path):
    """A learning test: 4k updates of small networks lift Pendulum's return from about -1400
    (random and untrained) to a deterministic evaluation above -600 (rl-zoo's recipe: ~-150 at 20k)."""
    torch.set_num_threads(1)
    cfg = compose_cfg(
        "algo=ddpg",
        "env=pendulum",
        "total_frames=5000",
        "algo.init_random_frames=1000",
        "algo.learning_starts=1000",
        "network.hidden=[64,64]",
        "algo.batch_size=128",
        "optim.lr=0.001",
        "eval.interval_frames=0",
        "eval.episodes=3",
        "logger.progress_bar=false",
        "checkpoint.interval_frames=0",
        "algo.save_buffer=false",
    )
    result = OffPolicyTrainer(cfg, tmp_path).train()
    rewards = scalars(tmp_path, "train/episode_reward")[:, 1]
    assert rewards[0] < -900
    assert result["eval_reward"] > -600, result


@pytest.mark.slow
def test_pendulum_recipe_reaches_rl_zoo(tmp_path):
    """The tuned recipe (rl-zoo's DDPG Pendulum) within its 20k steps: an evaluation >= -200."""
    OffPolicyTrainer(compose_cfg("algo=ddpg", "env=pendulum", "logger.progress_bar=false"), tmp_path).train()
    evals = scalars(tmp_path, "eval/reward_mean")
    assert evals[:, 1].max() >= -200, evals

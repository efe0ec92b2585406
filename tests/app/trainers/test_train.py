"""train.py end to end at tiny budgets, resume, and a short learning run."""

import math

import numpy as np
import pytest
import torch

from pg_modules.app.builders.envs import make_eval_env
from pg_modules.app.trainers import OnPolicyTrainer
from pg_modules.app.trainers.checkpoint import load_checkpoint
from pg_modules.app.trainers.evaluation import evaluate
from tests.helpers import compose_cfg, run_cli

TINY_CARTPOLE = [
    "total_frames=1200",
    "eval.interval_frames=600",
    "eval.episodes=2",
    "eval.max_steps=50",
    "collector.episodes_per_batch=4",
    "collector.frames_per_batch=128",
    "checkpoint.interval_frames=600",
    "env.num_envs=4",
    "logger.progress_bar=false",
]


def scalars(run_dir, name):
    return np.loadtxt(run_dir / "logs" / "scalars" / f"{name}.csv", delimiter=",", ndmin=2)


def test_cartpole_smoke_writes_config_logs_plot_and_checkpoint(tmp_path):
    result = run_cli(*TINY_CARTPOLE, f"hydra.run.dir={tmp_path}")
    assert result.returncode == 0, result.stderr[-3000:]
    assert (tmp_path / ".hydra" / "config.yaml").read_text().count("gamma: 0.99") == 1
    assert (tmp_path / "learning_curve.png").stat().st_size > 0
    assert len(scalars(tmp_path, "train/episode_reward")) >= 1
    evals = scalars(tmp_path, "eval/reward_mean")
    state = load_checkpoint(tmp_path)
    assert len(evals) >= 2 and evals[-1, 0] == state["frames"], "the final policy is evaluated"
    # within a collector chunk (128) of the budget, less the last unfinished batch of 4 episodes
    assert 1200 - 512 < state["frames"] < 1200 + 128 and state["updates"] >= 1
    assert not list(tmp_path.glob(".checkpoint-*")), "temporary checkpoint files left behind"


@pytest.mark.slow  # over 15 s (the default run stays under 6 minutes on 2 cores)
def test_resume_continues_the_run(tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    assert run_cli(*TINY_CARTPOLE, f"hydra.run.dir={first}").returncode == 0
    before = load_checkpoint(first)
    result = run_cli(*TINY_CARTPOLE, "total_frames=2400", f"resume={first}", f"hydra.run.dir={second}")
    assert result.returncode == 0, result.stderr[-3000:]
    after = load_checkpoint(second)
    # collection stops at the first collector chunk (collector.frames_per_batch=128) that reaches the budget
    assert after["updates"] > before["updates"] and 2400 - 512 < after["frames"] < 2400 + 128
    # logging continues from where the first run stopped
    assert scalars(second, "train/fps")[0, 0] > before["frames"]
    # a resumed trainer starts from the saved weights, optimizer state and counters
    resumed = OnPolicyTrainer(compose_cfg(*TINY_CARTPOLE, f"resume={first}"), tmp_path / "third")
    for key, value in before["loss"].items():
        torch.testing.assert_close(resumed.loss.state_dict()[key], value, equal_nan=True)
    assert resumed.frames == before["frames"] and resumed.optimizer.state_dict()["state"]
    # training wall time adds up over the resume (logged for the curves against time)
    assert 0 < before["wall_time"] < after["wall_time"] and resumed.wall_time == before["wall_time"]
    assert scalars(second, "train/wall_time")[0, 1] > before["wall_time"]
    resumed.collector.shutdown()


def test_reward_clipping_reaches_the_loss_only(tmp_path):
    """env.reward_clipping: the update trains on sign(reward); the logged episode totals stay raw."""
    from omegaconf import open_dict

    cfg = compose_cfg(
        "algo=a2c", "env=pendulum", "head=gaussian", "env.num_envs=2", "collector.steps_per_env=200", "logger.progress_bar=false"
    )
    with open_dict(cfg):
        cfg.env.reward_clipping = True
    trainer = OnPolicyTrainer(cfg, tmp_path)
    try:
        batch = next(iter(trainer.collector))
        raw = batch.get(("next", "reward")).clone()
        metrics = trainer._update(batch, 0)
    finally:
        trainer.collector.shutdown()
    assert (raw < -0.5).any(), "Pendulum's rewards are negative and below -1 at times"
    torch.testing.assert_close(batch.get(("next", "reward")), raw.sign())
    done = batch.get(("next", "done")).squeeze(-1)
    assert done.any(), "200 steps end Pendulum's episodes"
    torch.testing.assert_close(metrics["train/episode_reward"], float(raw.sum(1).mean()), rtol=1e-4, atol=1e-3)


@pytest.mark.slow  # a CLI subprocess run (10-20 s): pytest -m slow, which .ci/run runs
def test_resume_refuses_another_env(tmp_path):
    assert run_cli(*TINY_CARTPOLE, f"hydra.run.dir={tmp_path / 'a'}").returncode == 0
    result = run_cli(
        *TINY_CARTPOLE, "env=pendulum", "head=gaussian", f"resume={tmp_path / 'a'}", f"hydra.run.dir={tmp_path / 'b'}"
    )
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip() and "Warning" not in line and "warn" not in line]
    assert lines[-1].startswith("config error: resume = ") and "env=cartpole" in lines[-1]


@pytest.mark.slow  # a CLI subprocess run (10-20 s): pytest -m slow, which .ci/run runs
def test_resume_refuses_a_different_model(tmp_path):
    assert run_cli(*TINY_CARTPOLE, f"hydra.run.dir={tmp_path / 'a'}").returncode == 0
    result = run_cli(*TINY_CARTPOLE, "network.hidden=[16]", f"resume={tmp_path / 'a'}", f"hydra.run.dir={tmp_path / 'b'}")
    assert result.returncode == 2 and "does not fit this run's model" in result.stderr


def test_gaussian_head_on_continuous_env_runs(tmp_path):
    cfg = compose_cfg(
        "env=pendulum",
        "total_frames=800",
        "eval.interval_frames=0",
        "eval.episodes=1",
        "eval.max_steps=20",
        "collector.episodes_per_batch=2",
        "collector.frames_per_batch=200",
        "env.num_envs=2",
        "env.max_episode_steps=100",
        "logger.progress_bar=false",
    )
    result = OnPolicyTrainer(cfg, tmp_path).train()
    assert result["updates"] >= 1 and np.isfinite(result["eval_reward"])


def test_non_finite_loss_stops_with_a_clear_error_and_keeps_the_checkpoint(tmp_path):
    from pg_modules.app.trainers import TrainingDiverged

    cfg = compose_cfg(*TINY_CARTPOLE[:-1], "logger.progress_bar=false")
    trainer = OnPolicyTrainer(cfg, tmp_path)
    saved = trainer.save().read_bytes()
    with torch.no_grad():  # a diverged critic: collection still works, the loss does not
        for p in trainer.loss.critic_network_params.values(True, True):
            p.fill_(float("nan"))
    with pytest.raises(TrainingDiverged, match="non-finite loss"):
        trainer.train()
    # train() saves a checkpoint only after a successful update: the earlier one is intact
    assert (tmp_path / "checkpoint.pt").read_bytes() == saved


def test_cartpole_reward_rises(tmp_path):
    """A learning test: 16k frames of the default recipe lift the episode reward well above random (~22)."""
    torch.set_num_threads(1)
    cfg = compose_cfg("total_frames=16000", "eval.interval_frames=0", "eval.episodes=5", "logger.progress_bar=false")
    result = OnPolicyTrainer(cfg, tmp_path).train()
    rewards = scalars(tmp_path, "train/episode_reward")[:, 1]
    assert rewards[:3].mean() < 40
    assert rewards[-3:].mean() > 2 * rewards[:3].mean() and rewards[-3:].mean() > 60
    assert result["eval_reward"] > 60


def test_pong_from_pixels_smoke(tmp_path):
    """The Karpathy setup end to end: 2 envs, one whole episode per update, a few thousand frames."""
    result = run_cli(
        "env=pong",
        "env.num_envs=2",
        "total_frames=2500",
        "collector.episodes_per_batch=1",
        "collector.frames_per_batch=256",
        "eval.interval_frames=0",
        "eval.episodes=1",
        "eval.max_steps=50",
        "logger.progress_bar=false",
        f"hydra.run.dir={tmp_path}",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    rewards = scalars(tmp_path, "train/episode_reward")[:, 1]
    assert len(rewards) >= 1 and (-21 <= rewards).all() and (rewards <= 21).all()
    state = load_checkpoint(tmp_path)
    assert state["updates"] >= 1
    assert state["config"]["network"]["name"] == "karpathy" and state["config"]["head"]["name"] == "bernoulli"


@pytest.mark.slow
def test_cartpole_default_run_is_solved(tmp_path):
    """The README's promise: the default config reaches a 475 evaluation (about 40k frames, a minute)."""
    result = OnPolicyTrainer(compose_cfg("logger.progress_bar=false"), tmp_path).train()
    assert result["solved_at"] is not None and result["solved_at"] <= 300_000


# ------------------------------------------------------------------ actor-critic family
TINY_STEPS = [
    "total_frames=640",
    "eval.interval_frames=0",
    "eval.episodes=2",
    "eval.max_steps=50",
    "env.num_envs=4",
    "collector.steps_per_env=16",
    "logger.progress_bar=false",
]


@pytest.mark.parametrize(
    "algo, loss_keys",
    [
        ("a2c", {"loss_objective", "loss_critic"}),
        ("online_ac", {"loss_objective", "loss_critic"}),
        ("qac", {"loss_objective", "loss_critic"}),
        ("ppo", {"loss_objective", "loss_critic"}),
    ],
)
@pytest.mark.parametrize("env", ["cartpole", "pendulum"])
def test_actor_critic_algorithms_train_on_discrete_and_continuous_envs(tmp_path, algo, loss_keys, env):
    extra = ["algo.minibatch_size=32", "algo.epochs=2"] if algo == "ppo" else []
    if algo == "online_ac":
        extra.append("collector.steps_per_env=1")  # its own: one update per env step
    if env == "pendulum":
        extra.append("env.max_episode_steps=40")
    cfg = compose_cfg(f"algo={algo}", f"env={env}", *TINY_STEPS, *extra)
    trainer = OnPolicyTrainer(cfg, tmp_path)
    result = trainer.train()
    assert result["frames"] >= 640 and np.isfinite(result["eval_reward"])
    logged = {path.stem for path in (tmp_path / "logs" / "scalars" / "train").glob("loss_*.csv")}
    assert loss_keys <= logged, logged
    assert result["updates"] == math.ceil(640 / (4 * cfg.collector.steps_per_env))
    state = load_checkpoint(tmp_path)
    assert state["config"]["algo"]["name"] == algo


def test_ppo_takes_epochs_times_minibatches_gradient_steps_per_batch(tmp_path):
    cfg = compose_cfg("algo=ppo", *TINY_STEPS, "total_frames=128", "algo.epochs=3", "algo.minibatch_size=24", "optim=adam")
    trainer = OnPolicyTrainer(cfg, tmp_path)
    trainer.train()
    steps = {int(state["step"]) for state in trainer.optimizer.state.values()}
    # 2 batches of 64 frames, 3 epochs of ceil(64 / 24) = 3 minibatches
    assert steps == {2 * 3 * 3}


def test_anneal_lr_falls_linearly_to_zero(tmp_path):
    cfg = compose_cfg("algo=a2c", *TINY_STEPS, "optim.anneal_lr=true", "optim.lr=0.01")
    OnPolicyTrainer(cfg, tmp_path).train()
    lr = scalars(tmp_path, "train/lr")
    assert lr[0, 1] == pytest.approx(0.01) and np.all(np.diff(lr[:, 1]) < 0)
    np.testing.assert_allclose(lr[:, 1], 0.01 * (1 - (lr[:, 0] - 64) / 640), rtol=1e-6)


def test_anneal_frames_sets_the_schedules_length(tmp_path):
    # CleanRL's schedule over its 10M steps in a shorter run: the rate at the end is not 0
    cfg = compose_cfg("algo=a2c", *TINY_STEPS, "optim.anneal_lr=true", "optim.lr=0.01", "optim.anneal_frames=1280")
    OnPolicyTrainer(cfg, tmp_path).train()
    lr = scalars(tmp_path, "train/lr")
    np.testing.assert_allclose(lr[:, 1], 0.01 * (1 - (lr[:, 0] - 64) / 1280), rtol=1e-6)
    assert lr[-1, 1] > 0.004


@pytest.mark.slow  # learning runs, ~30 s together: .ci/run runs -m slow
@pytest.mark.parametrize(
    "algo, overrides",
    [
        ("a2c", ["total_frames=25000"]),
        ("online_ac", ["total_frames=20000", "optim=adam", "optim.lr=0.001"]),
        ("qac", ["total_frames=50000"]),
    ],
)
def test_actor_critics_reward_rises_on_cartpole(tmp_path, algo, overrides):
    """Learning tests: a few thousand updates lift CartPole's episode reward well above random (~22)."""
    torch.set_num_threads(1)
    cfg = compose_cfg(f"algo={algo}", *overrides, "eval.interval_frames=0", "eval.episodes=5", "logger.progress_bar=false")
    OnPolicyTrainer(cfg, tmp_path).train()
    rewards = scalars(tmp_path, "train/episode_reward")[:, 1]
    early, late = rewards[:5].mean(), rewards[-5:].mean()
    assert early < 40
    assert late > 2 * early and late > 60, (early, late)


@pytest.mark.slow  # a CLI subprocess run (10-20 s): pytest -m slow, which .ci/run runs
def test_a_fresh_run_into_a_folder_with_logs_is_refused_and_the_old_logs_kept(tmp_path):
    assert run_cli(*TINY_CARTPOLE, f"hydra.run.dir={tmp_path}").returncode == 0
    before = (tmp_path / "logs" / "scalars" / "train" / "fps.csv").read_bytes()
    result = run_cli(*TINY_CARTPOLE, f"hydra.run.dir={tmp_path}")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1].startswith(f"config error: run folder {tmp_path} already holds")
    assert (tmp_path / "logs" / "scalars" / "train" / "fps.csv").read_bytes() == before


@pytest.mark.parametrize("algo", ["a2c", "online_ac", "qac", "ppo"])
@pytest.mark.parametrize("env", ["inverted_pendulum", "hopper", "halfcheetah"])
def test_actor_critics_run_on_mujoco_with_their_recipes(tmp_path, algo, env):
    """Every algo x MuJoCo env pair composes (tuned recipes included), trains and evaluates."""
    overrides = [
        "total_frames=96",
        "env.num_envs=2",
        "collector.steps_per_env=16",
        "eval.episodes=1",
        "eval.max_steps=20",
        "eval.interval_frames=0",
        "logger.progress_bar=false",
    ]
    if algo == "ppo":
        overrides.append("algo.minibatch_size=16")
    if algo == "online_ac":
        overrides.remove("collector.steps_per_env=16")
    result = OnPolicyTrainer(compose_cfg(f"algo={algo}", f"env={env}", *overrides), tmp_path).train()
    assert result["frames"] >= 96 and result["updates"] >= 3 and np.isfinite(result["eval_reward"])


@pytest.mark.slow  # over 15 s (the default run stays under 6 minutes on 2 cores)
def test_resume_takes_hyperparameters_from_its_config_and_refuses_another_optimizer(tmp_path):
    steps = ["algo=ppo", *TINY_STEPS, "total_frames=128", "algo.minibatch_size=32"]
    assert run_cli(*steps, f"hydra.run.dir={tmp_path / 'a'}").returncode == 0
    resumed = OnPolicyTrainer(
        compose_cfg(
            *steps,
            "total_frames=256",
            "algo.entropy_coeff=0.25",
            "algo.gamma=0.5",
            "algo.clip_epsilon=0.3",
            "optim.lr=0.00123",
            f"resume={tmp_path / 'a'}",
        ),
        tmp_path / "b",
    )
    assert float(resumed.loss.entropy_coeff) == 0.25 and float(resumed.loss.clip_epsilon) == pytest.approx(0.3)
    assert float(resumed.loss.value_estimator.gamma) == 0.5
    assert resumed.optimizer.param_groups[0]["lr"] == 0.00123 and resumed.optimizer.state_dict()["state"]
    resumed.collector.shutdown()
    result = run_cli(*steps, "optim=rmsprop", f"resume={tmp_path / 'a'}", f"hydra.run.dir={tmp_path / 'c'}")
    assert result.returncode == 2 and "optim=adam" in result.stderr.strip().splitlines()[-1]


def test_reinforce_takes_its_entropy_and_critic_coefficients(tmp_path):
    trainer = OnPolicyTrainer(compose_cfg(*TINY_CARTPOLE, "algo.entropy_coeff=0.5", "algo.critic_coeff=0.25"), tmp_path)
    assert float(trainer.loss.entropy_coeff) == 0.5 and float(trainer.loss.critic_coeff) == 0.25
    trainer.collector.shutdown()


def test_a2c_collects_with_the_lean_sampler_and_learns_as_with_the_actor(tmp_path, monkeypatch):
    """The collector's CategoricalSampler and the device-less env change nothing: same batches
    (the sampler's log-probabilities up to float rounding: log_softmax for logits - logsumexp),
    same updates (A2C recomputes log-probabilities), for the same seed, as the ProbabilisticActor
    in a collector on a CPU env."""
    import pg_modules.app.trainers.on_policy as on_policy
    from pg_modules.app.trainers.collectors import StoppablePolicy
    from pg_modules.modules.collection import CategoricalSampler

    overrides = ["algo=a2c", "env=cartpole", "seed=3", "logger.progress_bar=false"]

    def run(name):
        trainer = OnPolicyTrainer(compose_cfg(*overrides), tmp_path / name)
        batches = []
        try:
            for i, batch in enumerate(trainer.collector):
                batches.append(batch.clone())
                trainer._update(batch, 0)
                if i == 30:
                    break
        finally:
            trainer.collector.shutdown()
        return trainer, batches

    lean, lean_batches = run("lean")
    # the sampler in the stop check that ends a batch at a signal
    assert isinstance(lean.collector.policy, StoppablePolicy) and isinstance(lean.collector.policy.policy, CategoricalSampler)
    assert lean.collector.policy.policy.actor is lean.actor
    assert lean.env.device is None
    monkeypatch.setattr(on_policy, "collection_policy", lambda actor, *_: actor)
    monkeypatch.setattr(on_policy, "_device_less_env", lambda cfg, device: False)
    plain, plain_batches = run("plain")
    assert plain.collector.policy.policy is plain.actor and plain.env.device == torch.device("cpu")
    for got, expected in zip(lean_batches, plain_batches, strict=True):
        assert set(got.keys(True, True)) == set(expected.keys(True, True))
        for key in expected.keys(True, True):
            if key == "action_log_prob":
                torch.testing.assert_close(got[key], expected[key], rtol=0, atol=1e-6)
            else:
                assert torch.equal(got[key], expected[key]), key
    for (name, got), expected in zip(lean.loss.state_dict().items(), plain.loss.state_dict().values(), strict=True):
        assert torch.equal(got, expected), name
    # evaluation runs the actor (greedy, deterministic): the same returns, twice over
    returns = []
    for trainer in (lean, plain, lean):
        env = make_eval_env(trainer.cfg.env, trainer.env, seed=7, num_envs=2)
        returns.append(evaluate(env, trainer.actor, 100))
        env.close()
    assert torch.equal(returns[0], returns[1]) and torch.equal(returns[0], returns[2])


@pytest.mark.parametrize("algo", ["a2c", "ppo"])
def test_rollout_values_change_no_update(tmp_path, monkeypatch, algo):
    """With a shared trunk the collector writes the critic's V(s) and the estimator keeps it
    (rollout values): the same batches and, over batches with episode ends, the same parameters
    as the trainer that runs the critic on every state in the estimator."""
    import pg_modules.app.trainers.on_policy as on_policy
    from pg_modules.modules.collection import collection_policy

    overrides = [f"algo={algo}", "env=cartpole", "seed=4", "network.shared_trunk=true", "logger.progress_bar=false"]
    if algo == "ppo":
        overrides += ["env.num_envs=4", "collector.steps_per_env=32", "algo.minibatch_size=32"]

    def run(name):
        trainer = OnPolicyTrainer(compose_cfg(*overrides), tmp_path / name)
        ends, initial = 0, {key: value.clone() for key, value in trainer.loss.state_dict().items()}
        try:
            for i, batch in enumerate(trainer.collector):
                ends += int(batch["next", "done"].sum())
                trainer._update(batch, 0)
                if i == 12:
                    break
        finally:
            trainer.collector.shutdown()
        return trainer, ends, initial

    kept, ends, initial = run("rollout_values")
    assert kept.rollout_values and "state_value" in kept.collection_policy.out_keys
    assert ends > 3, "batches with episode ends inside them"
    monkeypatch.setattr(on_policy, "collection_policy", lambda actor, *_: collection_policy(actor))
    recomputed, _, _ = run("recomputed")
    assert not recomputed.rollout_values
    for (name, got), expected in zip(kept.loss.state_dict().items(), recomputed.loss.state_dict().values(), strict=True):
        torch.testing.assert_close(got, expected, rtol=0, atol=1e-6, msg=name)
    assert any(not torch.equal(value, initial[key]) for key, value in kept.loss.state_dict().items()), "the updates moved it"


def test_resume_keeps_the_checkpoints_precision(tmp_path):
    """precision=auto resumes in the checkpoint's precision (the wrapped networks' parameter names
    depend on it); an explicit other precision is refused in one line."""
    from pg_modules.app.trainers.errors import ResumeError

    first = tmp_path / "first"
    trainer = OnPolicyTrainer(compose_cfg(*TINY_CARTPOLE, "total_frames=300", "precision=bfloat16"), first)
    trainer.train()
    assert load_checkpoint(first)["precision"] == "bfloat16"
    resumed = OnPolicyTrainer(
        compose_cfg(*TINY_CARTPOLE, "total_frames=600", "precision=auto", f"resume={first}"), tmp_path / "b"
    )
    assert resumed.precision == torch.bfloat16, "auto alone would pick float32 for an mlp"
    resumed.collector.shutdown()
    with pytest.raises(ResumeError, match="computed in bfloat16, this run asks for precision=float32"):
        OnPolicyTrainer(compose_cfg(*TINY_CARTPOLE, "precision=float32", f"resume={first}"), tmp_path / "c")


def test_evaluate_returns_the_first_episode_of_every_sub_env_without_storing_the_rollout():
    """evaluate keeps totals only; the same returns as a stored rollout read at each sub-env's
    first done (the last step where it never finished)."""
    from torchrl.envs import ExplorationType, set_exploration_type

    from pg_modules.app.builders.envs import make_env

    cfg = compose_cfg("env=cartpole", "env.num_envs=4")
    from pg_modules.app.algorithms import build_model

    env = make_env(cfg.env, seed=3, num_envs=4)
    actor, _ = build_model(cfg, env)
    for max_steps in (40, 500):
        env.set_seed(11)
        got = evaluate(env, actor, max_steps)
        env.set_seed(11)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            rollout = env.rollout(max_steps, actor, break_when_any_done=False)
        done = rollout.get(("next", "done")).squeeze(-1)
        totals = rollout.get(("next", "episode_reward")).squeeze(-1)
        first = torch.where(
            done.any(-1), done.float().argmax(-1), torch.full_like(done[:, 0], done.shape[-1] - 1, dtype=torch.long)
        )
        torch.testing.assert_close(got, totals.gather(-1, first.unsqueeze(-1)).squeeze(-1).float())
    env.close()


def test_evaluate_samples_actions_when_asked():
    """exploration=RANDOM evaluates the sampled policy: the same returns as a sampled rollout
    from the same seeds, and not the deterministic policy's."""
    from torchrl.envs import ExplorationType, set_exploration_type

    from pg_modules.app.algorithms import build_model
    from pg_modules.app.builders.envs import make_env

    cfg = compose_cfg("env=cartpole", "env.num_envs=8")
    env = make_env(cfg.env, seed=3, num_envs=8)
    actor, _ = build_model(cfg, env)
    env.set_seed(11)
    deterministic = evaluate(env, actor, 200)
    env.set_seed(11)
    torch.manual_seed(5)
    sampled = evaluate(env, actor, 200, exploration=ExplorationType.RANDOM)
    env.set_seed(11)
    torch.manual_seed(5)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        rollout = env.rollout(200, actor, break_when_any_done=False)
    done = rollout.get(("next", "done")).squeeze(-1)
    first = done.float().argmax(-1)
    assert done.any(-1).all()
    totals = rollout.get(("next", "episode_reward")).squeeze(-1)
    torch.testing.assert_close(sampled, totals.gather(-1, first.unsqueeze(-1)).squeeze(-1).float())
    assert not torch.equal(sampled, deterministic)
    env.close()

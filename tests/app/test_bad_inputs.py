"""Bad inputs across every config group and algorithm: each one ends in one line naming the
field, the value and what is allowed, exit code 2, before any env or trainer is built.

Most cases run in-process (compose the real config, call ``train.run``, which raises
``train.RunFailed``); the env factory and the trainer are replaced by tripwires, so a case that
got past validation fails loudly. Three cases run the real CLI for the exit code and a stderr of
exactly one line. Unknown keys and options are Hydra's, refused while composing.
"""

from __future__ import annotations

import re

import pytest
import torch
from hydra.errors import HydraException

from pg_modules.app import train
from pg_modules.app.config.command_line import hydra_error_line, override_error
from tests.helpers import CONF, compose_cfg, run_cli

TINY = [
    "total_frames=300",
    "eval.interval_frames=0",
    "eval.episodes=1",
    "eval.max_steps=20",
    "collector.episodes_per_batch=2",
    "collector.frames_per_batch=64",
    "env.num_envs=2",
    "logger.progress_bar=false",
]

#: (overrides, the field the one line must name, a fragment it must hold)
CASES = [
    # the top level
    (["seed=-1"], "seed", "integer in [0, 4294967295]"),
    (["seed=4294967296"], "seed", "4294967295"),  # numpy's limit, 2**32
    (["seed=1.5"], "seed", "integer"),
    (["seed=null"], "seed", "None"),
    (["seed=[1,2]"], "seed", "[1, 2]"),  # a list for a scalar
    (["total_frames=0"], "total_frames", "integer in [1, "),
    (["total_frames=1e5"], "total_frames", "integer"),
    (["threads=-1"], "threads", ">= 0"),
    (["device=gpu"], "device", "auto, cpu, cuda"),
    (["precision=fp16"], "precision", "auto, float32, bfloat16"),
    # eval, checkpoint, logger
    (["eval.episodes=0"], "eval.episodes", ">= 1"),
    (["eval.max_steps=null"], "eval.max_steps", "integer"),
    (["eval.stop_when_solved=maybe"], "eval.stop_when_solved", "true or false"),
    (["eval.interval_frames=-1"], "eval.interval_frames", ">= 0"),
    (["checkpoint.interval_frames=[5]"], "checkpoint.interval_frames", "integer"),
    (["checkpoint.keep=0"], "checkpoint.keep", ">= 1"),
    (["logger.interval_frames=-5"], "logger.interval_frames", ">= 0"),
    (["logger.progress_bar=2"], "logger.progress_bar", "true or false"),
    (["logger=wandb", "logger.project='my project!'"], "logger.project", "wandb project name"),
    (["logger=wandb", "logger.mode=cloud"], "logger.mode", "offline, online"),
    # collector
    (["collector.mode=chunks"], "collector.mode", "episodes, steps"),
    (["collector=multi_sync", "collector.workers=0"], "collector.workers", ">= 1"),
    (["collector.frames_per_batch=null"], "collector.frames_per_batch", "integer"),
    (["collector.kind=threads"], "collector.kind", "single, multi_sync, multi_async, ray"),
    (
        ["collector=multi_sync", "algo=a2c", "env=inverted_pendulum", "env.normalize_observations=true"],
        "env.normalize_observations",
        "collector=single",
    ),
    # env, every backend
    (["env.id=CartPol-v1"], "env.id", "close matches: CartPole-v1"),  # an id gymnasium does not know
    (["env.id=NoSuchEnv-v0"], "env.id", "not a registered gymnasium env id"),
    (["env.backend=gym_wrapper", "env.id=CartPole-v7"], "env.id", "not a registered gymnasium env id"),
    (["env.num_envs=0"], "env.num_envs", ">= 1"),
    (["env.num_envs=2.5"], "env.num_envs", "integer"),
    (["env.action_space=both"], "env.action_space", "discrete, continuous"),
    (["env.backend=unity"], "env.backend", "gym, gym_wrapper, pong, atari"),
    (["env.vectorization=async"], "env.vectorization", "auto, vector_entry_point, sync"),
    (["env=pendulum", "env.vectorization=vector_entry_point"], "env.vectorization", "no gymnasium vector entry point"),
    (["env=hopper", "env.reward_norm_gamma=2"], "env.reward_norm_gamma", "[0.0, 1.0]"),
    (["env=halfcheetah", "env.normalize_rewards=on"], "env.normalize_rewards", "true or false"),
    (["env.max_episode_steps=0"], "env.max_episode_steps", ">= 1 or null"),
    (["env.solved_reward=inf"], "env.solved_reward", "finite"),
    (["env=pong", "env.action_subset=[3,7]"], "env.action_subset", "ALE actions 0..5"),
    (["env=pong", "env.action_subset=3"], "env.action_subset", "ALE actions 0..5"),
    (["env=pong", "env.frameskip=0"], "env.frameskip", ">= 1"),
    (["env=pong", "env.id=ALE/Pongg-v5"], "env.id", "close matches: ALE/Pong-v5"),
    (["env=atari", "env.game=Pongg"], "env.game", "is not an ALE game"),
    (["env=atari", "env.stack=0"], "env.stack", ">= 1"),
    (["env=atari", "env.episodic_life=2"], "env.episodic_life", "true or false"),
    (["algo=ppo", "env=pong", "env.action_subset=[3,2]"], "env.action_subset", "use null"),
    # algo, every algorithm
    (["algo.gamma=1.5"], "algo.gamma", "[0.0, 1.0]"),
    (["algo.gamma=abc"], "algo.gamma", "number"),
    (["algo.gamma=null"], "algo.gamma", "number"),
    (["algo.baseline=median"], "algo.baseline", "none, batch_mean, running_mean, value"),
    (["algo.running_mean_decay=1.0"], "algo.running_mean_decay", "[0.0, 1.0)"),
    (["algo=reinforce", "collector.mode=steps"], "collector.mode", "whole episodes"),
    (["algo=a2c", "algo.estimator=vtrace"], "algo.estimator", "gae"),
    (["algo=a2c", "algo.lmbda=1.5"], "algo.lmbda", "[0.0, 1.0]"),
    (["algo=online_ac", "algo.critic_target=both"], "algo.critic_target", "td, mc"),
    (["algo=qac", "algo.separate_losses=1"], "algo.separate_losses", "true or false"),
    (["algo=qac", "algo.critic_coeff=-1"], "algo.critic_coeff", ">= 0.0"),
    (["algo=ppo", "algo.clip_epsilon=0"], "algo.clip_epsilon", "(0.0, 1.0)"),
    (["algo=ppo", "algo.minibatch_size=100000"], "algo.minibatch_size", "at most the batch"),
    (["algo=ppo", "collector.mode=episodes"], "collector.mode", "fixed-size rollouts"),
    (["algo=ppo", "algo.epochs=[4]"], "algo.epochs", "integer"),
    (["algo=ddpg", "env=cartpole"], "algo.name", "continuous action space"),
    (["algo=ddpg", "env=pendulum", "network=karpathy"], "network.name", "use network=mlp"),
    (["algo=ddpg", "env=pendulum", "algo.learning_starts=2000000"], "algo.learning_starts", "below algo.buffer_size"),
    (["algo=ddpg", "env=pendulum", "algo.tau=0"], "algo.tau", "(0.0, 1.0]"),
    (["algo=ddpg", "env=pendulum", "algo.noise=pink"], "algo.noise", "gaussian, ou, none"),
    (["algo=ddpg", "env=pendulum", "algo.buffer_dir=5"], "algo.buffer_dir", "folder path or null"),
    (["algo=ddpg", "env=pendulum", "algo.updates_per_frame=-1"], "algo.updates_per_frame", "> 0.0"),
    # network and head, and their pairings
    (["network=karpathy"], "network.name", "80x80 frames"),
    (["network=nature_cnn"], "network.name", "84x84 Atari frames"),
    (["network.hidden=[64,-1]"], "network.hidden", "positive layer widths"),
    (["network.hidden=64"], "network.hidden", "positive layer widths"),  # a scalar for a list
    (["network.activation=swish"], "network.activation", "tanh, relu, elu"),
    (["algo=a2c", "network.shared_trunk=true", "network.hidden=[]"], "network.hidden", "hidden layer to share"),
    (["head=gaussian"], "head.name", "discrete actions"),
    (["env=pendulum", "head=categorical"], "head.name", "continuous actions"),
    (["env=pong", "head=tanh_normal"], "head.name", "discrete actions"),
    (["env=pong", "env.action_subset=[1,2,3]"], "head.name", "exactly two actions"),
    (["env=pendulum", "head.init_sigma=0"], "head.init_sigma", "> 0.0"),
    (["env=pendulum", "head.sigma=adaptive"], "head.sigma", "fixed, learned, state_dependent"),
    # optim
    (["optim.lr=0"], "optim.lr", "> 0.0"),
    (["optim.lr=inf"], "optim.lr", "finite"),
    (["optim.lr=-1e-3"], "optim.lr", "> 0.0"),
    (["optim=rmsprop", "optim.alpha=1.0"], "optim.alpha", "[0.0, 1.0)"),
    (["optim.eps=0"], "optim.eps", "> 0.0"),
    (["optim.max_grad_norm=0"], "optim.max_grad_norm", "or null"),
    (["optim.anneal_lr=yes"], "optim.anneal_lr", "true or false"),
    (["optim.anneal_frames=0"], "optim.anneal_frames", ">= 1"),
    (["network.init=xavier"], "network.init", "default, orthogonal"),
    (["algo=ddpg", "env=pendulum", "algo.policy_frequency=0"], "algo.policy_frequency", ">= 1"),
    (["optim.name=adagrad"], "optim.name", "adam, rmsprop, sgd"),
    (["+optim.alpha=0.9"], "optim.alpha", "does not use it"),  # a key added with + that the option does not use
    (["+algo.gama=0.9"], "algo.gama", "did you mean algo.gamma?"),  # + lets an unknown key past Hydra
    (["+env.frameskip=2"], "env.frameskip", "is not a key of env with env.backend=gym"),  # pong's key, on a gym env
    (["algo=ddpg", "env=pendulum", "+algo.baseline=value"], "algo.baseline", "algo.name=ddpg"),
    # unknown keys at the top level and in the plain groups (+ lets them past Hydra)
    (["+foo=1"], "foo", "is not a key of the run config (it would be ignored)"),
    (["+eval.episode=3"], "eval.episode", "did you mean eval.episodes?"),
    (["+checkpoint.every=5"], "checkpoint.every", "is not a key of checkpoint"),
    # values that make an algorithm something else
    (["algo=online_ac", "collector.mode=episodes"], "collector.mode", "updates after every env step"),
    (["algo=online_ac", "collector.steps_per_env=5"], "collector.steps_per_env", "algo=a2c for longer rollouts"),
    (["algo=a2c", "algo.estimator=nstep", "algo.nstep=1000"], "algo.nstep", "at most collector.steps_per_env = 5"),
    (["algo=ppo", "algo.estimator=nstep", "algo.nstep=500"], "algo.nstep", "at most collector.steps_per_env"),
    (["env=pong", "env.action_subset=[2,2]"], "env.action_subset", "lists an ALE action twice"),
    (["total_frames=1000000000000000000000000000000"], "total_frames", "integer in [1, 4611686018427387904]"),
    (["resume={killed_before_first_save}"], "resume", "start it over in it with hydra.run.dir="),
    (
        ["algo=ddpg", "env=pendulum", "algo.buffer_storage=disk", "algo.buffer_dir=/proc/buffer"],
        "algo.buffer_dir",
        "cannot be created",
    ),
    (["algo=ddpg", "env=pendulum", "algo.buffer_dir=/tmp/buffer"], "algo.buffer_dir", "use it with algo.buffer_storage=disk"),
    # resume: {placeholders} are files the fixtures write
    (["resume=/nonexistent/run"], "resume", "no checkpoint at"),
    (["resume=5"], "resume", "run folder"),
    (["resume=''"], "resume", "run folder"),
    (["resume={no_checkpoint}"], "resume", "no checkpoint at"),
    (["resume={text}"], "resume", "is not a checkpoint"),
    (["resume={truncated}"], "resume", "truncated or corrupt checkpoint"),
    (["resume={empty}"], "resume", "is empty"),
    (["resume={not_ours}"], "resume", "not a train.py checkpoint"),
    (["resume={run}", "algo=a2c"], "resume", "trained with algo=reinforce, this run asks for algo=a2c"),
    (["resume={run}", "env=pendulum", "head=gaussian"], "resume", "trained with env=cartpole, this run asks for env=pendulum"),
    (["resume={checkpoint}", "optim=sgd"], "resume", "trained with optim=adam, this run asks for optim=sgd"),
    (["resume={run}", "precision=bfloat16"], "resume", "computed in float32, this run asks for precision=bfloat16"),
]

#: bad keys and options Hydra refuses while composing: (override, what the one line must name)
COMPOSE_CASES = [
    ("algo.gama=0.9", "algo.gama"),
    ("network.depth=3", "network.depth"),
    ("env=doom", "env=doom"),
    ("algo=sac", "algo=sac"),
    ("head=beta", "head=beta"),
]

#: overrides Hydra cannot parse
MALFORMED = ["seed=[1", "algo.gamma=0.5=3", "env=pong,"]


@pytest.fixture(scope="session")
def files(tmp_path_factory):
    """A real REINFORCE CartPole checkpoint (a tiny run) and the bad files around it."""
    from pg_modules.app.trainers import OnPolicyTrainer

    root = tmp_path_factory.mktemp("bad_inputs")
    run = root / "run"
    torch.set_num_threads(1)
    OnPolicyTrainer(compose_cfg(*TINY), run).train()
    checkpoint = run / "checkpoint.pt"
    data = checkpoint.read_bytes()
    paths = {
        "run": run,
        "checkpoint": checkpoint,
        "no_checkpoint": root / "empty_folder",
        "text": root / "notes.txt",
        "truncated": root / "truncated.pt",
        "empty": root / "empty.pt",
        "not_ours": root / "weights.pt",
    }
    paths["no_checkpoint"].mkdir()
    # what a kill during the very first save leaves: the config and logs, no checkpoint
    killed = paths["killed_before_first_save"] = root / "killed"
    (killed / ".hydra").mkdir(parents=True)
    (killed / ".hydra" / "config.yaml").write_text("seed: 0\n")
    (killed / "logs").mkdir()
    paths["text"].write_text("not a checkpoint\n")
    paths["truncated"].write_bytes(data[: len(data) // 2])
    paths["empty"].write_bytes(b"")
    torch.save({"weight": torch.zeros(2)}, paths["not_ours"])
    return paths


@pytest.fixture
def tripwires(monkeypatch):
    """Building an env (ours or gymnasium's) or a trainer fails the test: validation must stop a
    bad input first, and must not build one itself."""
    import gymnasium

    import pg_modules.app.builders.envs
    import pg_modules.app.trainers.base

    def built(*args, **kwargs):
        raise AssertionError("an env or a trainer was built for a bad input")

    monkeypatch.setattr(pg_modules.app.builders.envs, "make_env", built)
    monkeypatch.setattr(pg_modules.app.trainers.base.Trainer, "__init__", built)
    monkeypatch.setattr(gymnasium, "make", built)
    monkeypatch.setattr(gymnasium, "make_vec", built)


def test_the_bad_inputs_cover_every_key_of_the_config_and_every_algo():
    """Each top-level key and group of the composed config, and each ``conf/algo/`` option, has a
    bad value among the cases; no case is listed twice."""
    inputs = {tuple(overrides) for overrides, _, _ in CASES} | {override for override, _ in COMPOSE_CASES} | set(MALFORMED)
    assert len(inputs) == len(CASES) + len(COMPOSE_CASES) + len(MALFORMED)
    groups = {field.split(".")[0] for _, field, _ in CASES}
    assert set(compose_cfg().keys()) <= groups
    algos = {o.split("=")[1] for overrides, _, _ in CASES for o in overrides if o.startswith("algo=")}
    assert algos == {path.stem for path in (CONF / "algo").glob("*.yaml")}


@pytest.mark.parametrize("overrides, field, fragment", CASES, ids=[" ".join(case[0]) for case in CASES])
def test_a_bad_input_fails_in_one_line_before_anything_is_built(overrides, field, fragment, files, tripwires, tmp_path):
    overrides = [o.format(**files) for o in overrides]
    cfg = compose_cfg(*overrides)
    with pytest.raises(train.RunFailed) as error:
        train.run(cfg, str(tmp_path))
    message = str(error.value)
    assert error.value.exit_code == 2
    assert "\n" not in message
    assert re.fullmatch(rf"config error: {re.escape(field)} = .+: .+", message), message
    assert fragment in message, message
    assert not (tmp_path / "logs").exists() and not (tmp_path / "checkpoint.pt").exists()


@pytest.mark.parametrize("override, named", COMPOSE_CASES)
def test_an_unknown_key_or_option_is_refused_while_composing_in_one_line(override, named):
    with pytest.raises(HydraException) as error:
        compose_cfg(override)
    line = hydra_error_line(error.value)
    assert "\n" not in line and line.startswith(named), line
    if "=" in named and "." not in named:  # an unknown option: the line lists the group's options
        assert "is one of" in line
    assert override_error([override], CONF) == f"config error: {line}"


@pytest.mark.parametrize("override", MALFORMED)
def test_a_malformed_override_is_one_line_naming_it(override):
    line = override_error(["algo=ppo", override], CONF)
    assert line.startswith(f"config error: {override}: not a Hydra override (") and "\n" not in line, line


@pytest.mark.parametrize(
    "overrides, expected",
    [
        (["seed=4294967296"], "config error: seed = 4294967296: must be an integer in [0, 4294967295]"),
        (["env.id=CartPol-v1"], "config error: env.id = 'CartPol-v1': is not a registered gymnasium env id; close matches: "),
        (["resume={text}"], "config error: resume = '{text}': is not a checkpoint"),
    ],
)
def test_the_cli_exits_2_with_exactly_one_line(overrides, expected, files, tmp_path):
    overrides = [o.format(**files) for o in overrides]
    result = run_cli(*overrides, f"hydra.run.dir={tmp_path}")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(expected.format(**files)), result.stderr
    assert not (tmp_path / "logs").exists() and not (tmp_path / "checkpoint.pt").exists()


#: command lines :func:`pg_modules.app.config.command_line.override_error` refuses before Hydra starts:
#: (argv, the start of the one line)
COMMAND_LINES = [
    (["collector=single", "collector.workers=2"], "config error: collector.workers = 2: is not a key of this config"),
    (
        ["env.id=CartPöle-v1"],
        "config error: env.id=CartPöle-v1: not a Hydra override: a value with non-ASCII characters needs quotes",
    ),
    (["~algo"], "config error: ~algo: every run needs one algo option: choose one with algo=<name>"),
    (["algo=null"], "config error: algo=null: every run needs one algo option"),
    (["tuned=null"], "config error: tuned=null: no such recipe; tuned is one of a2c_atari"),
    (["foo"], "config error: foo: not a Hydra override: give key=value"),
    (["tuned=nonexistent"], "config error: tuned=nonexistent: no such recipe; tuned is one of a2c_atari"),
    (["hydra.run.dir="], "config error: hydra.run.dir = '': is empty"),
    (["hydra.run.dir=/proc/no/run"], "config error: hydra.run.dir = '/proc/no/run': cannot be created: /proc"),
    (["algo=ppo", "hydra.run.dir=/tmp/x", "algo.gama=1"], "config error: algo.gama = 1: is not a key of this config"),
    (["-m", "algo=ppo,sac"], "config error: algo=sac: no such option"),
    (
        ["-m", "seed=0,1", "algo.gamma=0.9,2"],
        "config error: algo.gamma = 2: must be a number in [0.0, 1.0] (in the sweep's job seed=0 algo.gamma=2)",
    ),
    (["-m", "seed=0,1", "hydra.sweep.dir=/proc/sweep"], "config error: hydra.sweep.dir = '/proc/sweep': cannot be created"),
]


@pytest.mark.parametrize("argv, start", COMMAND_LINES, ids=[" ".join(argv) for argv, _ in COMMAND_LINES])
def test_a_command_line_hydra_would_refuse_is_one_line(argv, start):
    line = override_error(argv, CONF)
    assert line is not None and "\n" not in line and line.startswith(start), line
    if "collector.workers" in start:  # the options that do have the key
        assert line.endswith("collector.workers is a key of collector=multi_async, multi_sync, ray"), line


def test_good_command_lines_and_hydras_own_flags_pass():
    assert override_error(["-m", "algo=reinforce,a2c", "seed=0,1"], CONF) is None
    # quoted, Hydra parses it; the config check then names the field, still before Hydra makes a folder
    assert override_error(["env.id='CartPöle-v1'"], CONF).startswith("config error: env.id = 'CartPöle-v1': is not a registered")
    assert override_error(["--cfg", "job", "foo"], CONF) is None  # Hydra's flags: left to Hydra
    assert override_error(["algo=ppo", "~tuned"], CONF) is None  # a run without its recipe


def test_the_cli_refuses_an_empty_or_unwritable_run_folder_before_writing(tmp_path):
    for folder, fragment in (("", "is empty"), ("/proc/no/run", "cannot be created")):
        result = run_cli(f"hydra.run.dir={folder}", timeout=120)
        assert result.returncode == 2, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and fragment in lines[0], result.stderr


def test_logger_wandb_online_without_an_api_key_is_one_line(monkeypatch, tmp_path, tripwires):
    pytest.importorskip("wandb")
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("NETRC", str(tmp_path / "netrc"))  # an empty one: no wandb login
    (tmp_path / "netrc").write_text("")
    with pytest.raises(train.RunFailed) as error:
        train.run(compose_cfg("logger=wandb", "logger.mode=online"), str(tmp_path / "run"))
    assert str(error.value) == (
        "config error: logger.mode = 'online': needs a wandb API key: run `wandb login` or set WANDB_API_KEY, "
        "or use logger.mode=offline"
    )

import pytest
import torch

from pg_modules.app.config import ConfigError
from pg_modules.app.config.validation import validate
from tests.helpers import compose_cfg, run_cli


def test_default_config_is_valid_and_complete():
    cfg = compose_cfg()
    validate(cfg)
    assert cfg.algo.name == "reinforce" and cfg.env.id == "CartPole-v1"
    assert cfg.head.name == "categorical" and cfg.network.name == "mlp"


def test_pong_picks_its_network_head_and_optimizer():
    cfg = compose_cfg("env=pong")
    validate(cfg)
    assert (cfg.network.name, cfg.head.name, cfg.optim.name) == ("karpathy", "bernoulli", "rmsprop")
    assert cfg.algo.reset_on_reward and cfg.collector.episodes_per_batch == 10
    # the command line still wins over the env's choices
    assert compose_cfg("env=pong", "network=atari_cnn").network.name == "atari_cnn"


@pytest.mark.parametrize(
    "overrides, field",
    [
        (["total_frames=-5"], "total_frames"),
        (["algo.gamma=1.5"], "algo.gamma"),
        (["algo.gamma=abc"], "algo.gamma"),
        (["env.num_envs=0"], "env.num_envs"),
        (["collector.episodes_per_batch=0"], "collector.episodes_per_batch"),
        (["optim.name=adagrad"], "optim.name"),
        (["optim.lr=0"], "optim.lr"),
        (["algo.baseline=median"], "algo.baseline"),
        (["algo.return_type=sum"], "algo.return_type"),
        (["head=gaussian"], "head.name"),
        (["env=pendulum", "head=categorical"], "head.name"),
        (["env=pong", "head=tanh_normal"], "head.name"),
        (["network=karpathy"], "network.name"),
        (["device=tpu"], "device"),
        (["resume=/nonexistent/run"], "resume"),
        (["eval.stop_when_solved=maybe"], "eval.stop_when_solved"),
        (["env=pong", "env.action_subset=[3,7]"], "env.action_subset"),
        (["threads=-1"], "threads"),
        # the actor-critic family
        (["algo=a2c", "algo.estimator=vtrace"], "algo.estimator"),
        (["algo=a2c", "algo.lmbda=1.5"], "algo.lmbda"),
        (["algo=a2c", "algo.nstep=0"], "algo.nstep"),
        (["algo=online_ac", "algo.critic_target=both"], "algo.critic_target"),
        (["algo=ppo", "algo.clip_epsilon=0"], "algo.clip_epsilon"),
        (["algo=ppo", "algo.clip_value=-1"], "algo.clip_value"),
        (["algo=ppo", "algo.epochs=0"], "algo.epochs"),
        (["algo=ppo", "algo.minibatch_size=100000"], "algo.minibatch_size"),
        (["algo=ppo", "algo.normalize_advantage=maybe"], "algo.normalize_advantage"),
        (["algo=ppo", "collector.mode=episodes"], "collector.mode"),
        (["algo=reinforce", "collector.mode=steps"], "collector.mode"),
        (["algo=qac", "algo.separate_losses=1"], "algo.separate_losses"),
        (["algo=a2c", "collector.mode=chunks"], "collector.mode"),
        (["algo=a2c", "collector.steps_per_env=0"], "collector.steps_per_env"),
        (["algo=a2c", "optim.anneal_lr=yes"], "optim.anneal_lr"),
        (["algo=a2c", "network.shared_trunk=sometimes"], "network.shared_trunk"),
        (["algo=a2c", "network.shared_trunk=true", "network.hidden=[]"], "network.hidden"),
        (["env=pendulum", "head.clip=2"], "head.clip"),
        (["env=halfcheetah", "env.normalize_rewards=on"], "env.normalize_rewards"),
        (["env=hopper", "env.reward_norm_gamma=2"], "env.reward_norm_gamma"),
        (["env.vectorization=async"], "env.vectorization"),
        (["algo=qac", "env=inverted_pendulum", "head=categorical"], "head.name"),
    ],
)
def test_bad_values_name_the_field(overrides, field):
    with pytest.raises(ConfigError) as error:
        validate(compose_cfg(*overrides))
    assert str(error.value).startswith(f"{field} = ")


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the message on a CPU-only machine")
def test_cuda_on_cpu_machine_is_refused():
    with pytest.raises(ConfigError, match="CUDA is not available"):
        validate(compose_cfg("device=cuda"))


def test_cli_exits_with_one_line_before_building_anything(tmp_path):
    result = run_cli("algo.gamma=2", f"hydra.run.dir={tmp_path}")
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines == ["config error: algo.gamma = 2: must be a number in [0.0, 1.0]"]
    assert not (tmp_path / "logs").exists() and not (tmp_path / "checkpoint.pt").exists()


def test_cli_unknown_group_option_lists_choices(tmp_path):
    result = run_cli("env=doom", f"hydra.run.dir={tmp_path}")
    assert result.returncode != 0
    # Hydra's message, or the one line of pg_modules.app.config.command_line.override_error where train.py checks first
    assert ("Available options in 'env'" in result.stderr or "env is one of" in result.stderr) and "cartpole" in result.stderr


def test_cli_unknown_key_is_refused(tmp_path):
    result = run_cli("algo.gama=0.9", f"hydra.run.dir={tmp_path}")
    assert result.returncode != 0 and "gama" in result.stderr


@pytest.mark.parametrize("algo", ["reinforce", "a2c", "online_ac", "qac", "ppo"])
@pytest.mark.parametrize("env", ["cartpole", "pendulum", "inverted_pendulum", "hopper", "halfcheetah", "pong"])
def test_every_algo_env_pair_composes_and_validates(algo, env):
    cfg = compose_cfg(f"algo={algo}", f"env={env}")
    validate(cfg)
    assert cfg.algo.name == algo and cfg.env.name == env


def test_recipes_pick_their_optimizer_and_the_command_line_wins():
    assert compose_cfg("algo=a2c").optim.name == "rmsprop"  # SB3's A2C
    assert compose_cfg("algo=qac").optim.name == "sgd"
    assert compose_cfg("algo=ppo").optim.name == "adam"
    assert compose_cfg("algo=a2c", "optim=adam").optim.name == "adam"
    ppo_cartpole = compose_cfg("algo=ppo", "env=cartpole")
    assert (ppo_cartpole.algo.epochs, ppo_cartpole.algo.lmbda, ppo_cartpole.optim.anneal_lr) == (20, 0.8, True)


@pytest.mark.parametrize("algo", ["a2c", "ppo"])
def test_actor_critic_pong_takes_the_standard_atari_setup(algo):
    """algo=a2c|ppo env=pong: env=atari's setup and its tuned recipe (REINFORCE keeps Karpathy's)."""
    pong, atari = compose_cfg(f"algo={algo}", "env=pong"), compose_cfg(f"algo={algo}", "env=atari")
    assert pong.env.name == "pong" and pong.env.backend == "atari" and pong.env.game == "Pong"
    for key, value in atari.env.items():
        if key not in ("name", "solved_reward"):
            assert pong.env[key] == value, key
    assert pong.env.solved_reward == 18 and atari.env.solved_reward is None
    for group in ("network", "head", "algo", "collector"):
        assert pong[group] == atari[group], group
    assert compose_cfg("env=pong").env.backend == "pong"


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["algo=a2c", "collector=multi_sync"],
        ["algo=online_ac", "logger=wandb"],
        ["algo=qac", "logger=tensorboard"],
        ["algo=ppo", "env=pong", "collector=ray"],
        ["algo=a2c", "env=atari", "optim=sgd"],
        ["env=pong", "collector=multi_async"],
        ["algo=ddpg", "env=halfcheetah"],
        ["algo=ppo", "env=pendulum", "head=tanh_normal"],
        ["algo=a2c", "env=pong", "network=atari_cnn"],
    ],
)
def test_every_key_of_every_group_is_declared_in_its_schema(overrides):
    """The schemas (pg_modules/*/schema.py) are the one place that declares a group's keys:
    a key the yamls compose but no schema declares would go unchecked."""
    from pg_modules.app.config.validation import schemas

    cfg = compose_cfg(*overrides)
    declared = {}
    for schema in schemas():
        keys = schema.keys(cfg)
        declared.setdefault(schema.group, set()).update(keys)
    top = {key for key, value in cfg.items() if not hasattr(value, "keys")}
    assert top <= declared[""], top - declared[""]
    for group in ("algo", "env", "network", "head", "optim", "collector", "logger", "eval", "checkpoint"):
        undeclared = set(cfg[group]) - declared[group]
        assert not undeclared, f"{group}: {sorted(undeclared)} in the composed config, in no schema"


def test_an_options_names_come_from_the_code_it_configures():
    """per_option builds a group's options from the runtime's one list of names, in its order:
    a schema of a name the runtime does not know is refused when the schema is built."""
    from pg_modules.app.config import Bool, Schema, per_option
    from pg_modules.app.schemas.network import HEAD
    from pg_modules.modules.actors import HEADS

    assert tuple(HEAD.options) == HEADS
    with pytest.raises(ValueError, match="unknown options"):
        per_option("head", HEADS, {"gausian": Schema("head", (Bool("clip"),))})

import pytest
import torch

from pg_modules.config import ConfigError, validate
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
    result = run_cli("env=atari", f"hydra.run.dir={tmp_path}")
    assert result.returncode != 0
    assert "Available options in 'env'" in result.stderr and "cartpole" in result.stderr


def test_cli_unknown_key_is_refused(tmp_path):
    result = run_cli("algo.gama=0.9", f"hydra.run.dir={tmp_path}")
    assert result.returncode != 0 and "gama" in result.stderr

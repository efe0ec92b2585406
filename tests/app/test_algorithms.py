"""The algorithm registry: one file per ``algo=`` option, and everything that asks about an algorithm
asks its :class:`~pg_modules.app.algorithms.base.Algorithm`."""

from pathlib import Path

import pytest
from omegaconf import OmegaConf, open_dict

import pg_modules.app.algorithms as algorithms
from pg_modules.app.algorithms import ALGO, ALGORITHMS, algorithm, build_loss, build_model, critic_kind
from pg_modules.app.algorithms.base import BATCH_MODE, GAMMA, Algorithm
from pg_modules.app.builders.envs import make_env
from pg_modules.app.config import CONF_DIR, ConfigError
from pg_modules.app.trainers import OffPolicyTrainer, OnPolicyTrainer, trainer_class
from pg_modules.objectives import A2CLoss, ClipPPOLoss, DPGLoss, QActorCriticLoss, ReinforceLoss
from tests.helpers import compose_cfg

#: each algorithm's loss class and an env it runs on
LOSSES = {
    "reinforce": (ReinforceLoss, "cartpole"),
    "a2c": (A2CLoss, "cartpole"),
    "online_ac": (A2CLoss, "cartpole"),
    "qac": (QActorCriticLoss, "cartpole"),
    "ppo": (ClipPPOLoss, "cartpole"),
    "ddpg": (DPGLoss, "pendulum"),
}


def test_one_algorithm_per_yaml_and_per_file():
    yamls = sorted(path.stem for path in Path(CONF_DIR, "algo").glob("*.yaml"))
    files = sorted(path.stem for path in Path(algorithms.__file__).parent.glob("*.py"))
    assert sorted(ALGORITHMS) == yamls == sorted(LOSSES)
    assert set(files) - {"__init__", "base"} == set(ALGORITHMS)
    assert all(ALGORITHMS[name].name == name for name in ALGORITHMS)
    assert list(ALGO.options) == list(ALGORITHMS)


@pytest.mark.parametrize("name", list(LOSSES))
def test_each_yaml_sets_exactly_the_keys_of_its_schema(name):
    cfg = compose_cfg(f"algo={name}")
    assert set(cfg.algo) == {"name", *ALGORITHMS[name].schema.keys()}
    ALGO.check(compose_cfg(f"algo={name}", f"env={LOSSES[name][1]}"))


@pytest.mark.parametrize("name", list(LOSSES))
def test_each_algorithm_builds_its_model_and_loss(name):
    loss_class, env_name = LOSSES[name]
    cfg = compose_cfg(f"algo={name}", f"env={env_name}", "env.num_envs=2", "network.hidden=[8]")
    env = make_env(cfg.env, num_envs=2)
    try:
        actor, critic = build_model(cfg, env)
        assert (critic is None) == (critic_kind(cfg.algo, cfg.env.action_space) is None)
        assert isinstance(build_loss(cfg.algo, actor, critic), loss_class)
    finally:
        env.close()


def test_the_traits_pick_the_trainer_and_the_update():
    assert {name for name, a in ALGORITHMS.items() if a.off_policy} == {"ddpg"}
    assert {name for name, a in ALGORITHMS.items() if a.epochs} == {"ppo"}
    assert all(trainer_class(name) is (OffPolicyTrainer if a.off_policy else OnPolicyTrainer) for name, a in ALGORITHMS.items())
    assert {name: a.batch_mode for name, a in ALGORITHMS.items()} == {
        "reinforce": "episodes",
        "a2c": None,
        "online_ac": "steps",
        "qac": None,
        "ppo": "steps",
        "ddpg": "steps",
    }


@pytest.mark.parametrize("name", [name for name, a in ALGORITHMS.items() if a.batch_mode is not None])
def test_an_algorithm_refuses_the_other_batch_mode(name):
    mode = ALGORITHMS[name].batch_mode
    other = "steps" if mode == "episodes" else "episodes"
    cfg = compose_cfg(f"algo={name}", f"env={LOSSES[name][1]}", f"collector.mode={other}")
    with pytest.raises(ConfigError, match=rf"^collector.mode = '{other}': algo={name} "):
        ALGO.check(cfg)


@pytest.mark.parametrize(
    "case, expected",
    [
        ({"name": "reinforce", "baseline": "none"}, None),
        ({"name": "reinforce", "baseline": "value"}, "state_value"),
        ({"name": "qac"}, "action_value"),
        ({"name": "a2c"}, "state_value"),
        ({"name": "ddpg"}, "state_action_value"),
    ],
)
def test_critic_kind(case, expected):
    assert critic_kind(OmegaConf.create(case), "discrete") == expected


def test_an_unknown_name_is_refused_in_one_line():
    with pytest.raises(
        ValueError, match=r"^algo.name must be one of \('reinforce', 'a2c', 'online_ac', 'qac', 'ppo', 'ddpg'\), got 'sac'$"
    ):
        algorithm("sac")
    with pytest.raises(ConfigError, match="^algo.name = 'sac': must be one of reinforce, a2c, online_ac, qac, ppo, ddpg$"):
        cfg = compose_cfg()
        with open_dict(cfg):
            cfg.algo.name = "sac"
        ALGO.check(cfg)


def test_batch_mode_runs_where_the_rules_place_it():
    seen = []
    first = Algorithm("toy", (GAMMA,), loss=lambda *args: None, rules=(lambda cfg: seen.append("rule"),), batch_mode="steps")
    placed = Algorithm(
        "toy", (GAMMA,), loss=lambda *args: None, rules=(lambda cfg: seen.append("rule"), BATCH_MODE), batch_mode="steps"
    )
    cfg = OmegaConf.create({"algo": {"gamma": 0.9}, "collector": {"mode": "episodes"}})
    with pytest.raises(ConfigError, match="algo=toy"):
        first.schema.check(cfg)
    assert seen == []
    with pytest.raises(ConfigError, match="algo=toy"):
        placed.schema.check(cfg)
    assert seen == ["rule"]

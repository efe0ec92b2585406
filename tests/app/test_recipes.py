"""Every ``conf/tuned/*.yaml`` that names a source is that source, field by field.

For each recipe a table gives, per config key, the source's own name for it and its value (read
off the source: CleanRL's ``Args`` and wrappers, Stable-Baselines3's constructor defaults,
rl-baselines3-zoo's ``hyperparams/*.yml``, Karpathy's ``pg-pong.py``). The tests check that

* the composed config (``algo=<a> env=<e>``, which loads the recipe) holds each value;
* every key the recipe file sets is in its table, or is a deliberate difference, or is our own
  bookkeeping (evaluation, checkpoints, the env's name and solved score);
* every deliberate difference is stated under "Deliberate differences" in the file that makes
  it, and really differs from the source.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytest
import yaml
from omegaconf import OmegaConf

from tests.helpers import CONF, compose_cfg

# ------------------------------------------------------------------------------- the sources
#: CleanRL's ppo_atari.py: Args, make_env's wrappers on *NoFrameskip-v4, Agent, the loss
CLEANRL_PPO_ATARI = {
    "algo.name": ("ppo_atari.py", "ppo"),
    "env.num_envs": ("num_envs", 8),
    "collector.steps_per_env": ("num_steps", 128),
    "optim.name": ("optim.Adam", "adam"),
    "optim.lr": ("learning_rate", 2.5e-4),
    "optim.eps": ("Adam(eps=1e-5)", 1e-5),
    "optim.anneal_lr": ("anneal_lr", True),
    "optim.anneal_frames": ("num_iterations x batch_size: (10M // 1024) x 1024, the lr schedule's length", 9_999_360),
    "optim.max_grad_norm": ("max_grad_norm", 0.5),
    "algo.gamma": ("gamma", 0.99),
    "algo.estimator": ("GAE", "gae"),
    "algo.lmbda": ("gae_lambda", 0.95),
    "algo.epochs": ("update_epochs", 4),
    "algo.minibatch_size": ("num_envs * num_steps / num_minibatches (4)", 256),
    "algo.normalize_advantage": ("norm_adv (per minibatch)", True),
    "algo.clip_epsilon": ("clip_coef", 0.1),
    "algo.clip_value": ("clip_vloss, by clip_coef", 0.1),
    "algo.entropy_coeff": ("ent_coef", 0.01),
    "algo.critic_coeff": ("vf_coef 0.5 x v_loss's 0.5", 0.25),
    "algo.loss_critic_type": ("(newvalue - b_returns) ** 2", "l2"),
    "algo.separate_losses": ("one loss through the shared trunk", False),
    "network.name": ("Agent.network (Nature CNN)", "nature_cnn"),
    "network.hidden": ("Linear(64 * 7 * 7, 512)", 512),
    "network.shared_trunk": ("actor and critic on Agent.network", True),
    "head.name": ("Categorical(logits=...)", "categorical"),
    "env.backend": ("ALE", "atari"),
    "env.action_space": ("Discrete: the minimal action set", "discrete"),
    "env.repeat_action_probability": ("*NoFrameskip-v4", 0.0),
    "env.frameskip": ("MaxAndSkipEnv(skip=4)", 4),
    "env.maxpool": ("MaxAndSkipEnv: max of the last two frames", True),
    "env.noop_max": ("NoopResetEnv(noop_max=30)", 30),
    "env.episodic_life": ("EpisodicLifeEnv", True),
    "env.fire_reset": ("FireResetEnv", True),
    "env.reward_clipping": ("ClipRewardEnv", True),
    "env.height": ("ResizeObservation((84, 84))", 84),
    "env.width": ("ResizeObservation((84, 84))", 84),
    "env.grayscale": ("GrayScaleObservation", True),
    "env.stack": ("FrameStack(4)", 4),
    "env.max_episode_frames": ("*NoFrameskip-v4: max_num_frames_per_episode", 108_000),
}

#: Stable-Baselines3's A2C: A2C.__init__'s defaults (RMSprop as A2C sets it up)
SB3_A2C = {
    "algo.name": ("A2C", "a2c"),
    "collector.steps_per_env": ("n_steps", 5),
    "optim.name": ("use_rms_prop", "rmsprop"),
    "optim.lr": ("learning_rate", 7e-4),
    "optim.alpha": ("RMSprop(alpha=0.99)", 0.99),
    "optim.eps": ("rms_prop_eps", 1e-5),
    "optim.anneal_lr": ("learning_rate: a constant", False),
    "optim.max_grad_norm": ("max_grad_norm", 0.5),
    "algo.gamma": ("gamma", 0.99),
    "algo.estimator": ("RolloutBuffer.compute_returns_and_advantage", "gae"),
    "algo.lmbda": ("gae_lambda", 1.0),
    "algo.critic_target": ("returns = advantages + values", "td"),
    "algo.entropy_coeff": ("ent_coef", 0.0),
    "algo.critic_coeff": ("vf_coef x F.mse_loss", 0.5),
    "algo.loss_critic_type": ("F.mse_loss", "l2"),
}

#: SB3's MlpPolicy (ActorCriticPolicy): separate 64-64 tanh networks, ortho_init
SB3_MLP_POLICY = {
    "network.name": ("MlpPolicy", "mlp"),
    "network.hidden": ("net_arch pi=[64, 64], vf=[64, 64]", [64, 64]),
    "network.activation": ("activation_fn=nn.Tanh", "tanh"),
    "network.shared_trunk": ("separate pi and vf networks", False),
    "network.init": ("ortho_init=True", "orthogonal"),
}

#: SB3's PPO: PPO.__init__'s defaults, Adam with ActorCriticPolicy's eps
SB3_PPO = {
    "algo.name": ("PPO", "ppo"),
    "optim.name": ("optimizer_class=th.optim.Adam", "adam"),
    "optim.eps": ("ActorCriticPolicy: Adam eps=1e-5", 1e-5),
    "algo.normalize_advantage": ("normalize_advantage (per minibatch)", True),
    "algo.clip_value": ("clip_range_vf=None", None),
    "algo.critic_coeff": ("vf_coef x F.mse_loss", 0.5),
    "algo.loss_critic_type": ("F.mse_loss", "l2"),
    "algo.estimator": ("RolloutBuffer.compute_returns_and_advantage", "gae"),
    "optim.max_grad_norm": ("max_grad_norm", 0.5),
}

#: SB3's AtariWrapper on *NoFrameskip-v4 with rl-zoo's frame_stack 4, CnnPolicy (shared Nature CNN)
SB3_ATARI = {
    "env.backend": ("ALE", "atari"),
    "env.action_space": ("Discrete: the minimal action set", "discrete"),
    "env.repeat_action_probability": ("*NoFrameskip-v4", 0.0),
    "env.frameskip": ("AtariWrapper frame_skip", 4),
    "env.maxpool": ("MaxAndSkipEnv: max of the last two frames", True),
    "env.noop_max": ("AtariWrapper noop_max", 30),
    "env.episodic_life": ("AtariWrapper terminal_on_life_loss", True),
    "env.fire_reset": ("FireResetEnv", True),
    "env.reward_clipping": ("AtariWrapper clip_reward", True),
    "env.height": ("AtariWrapper screen_size", 84),
    "env.width": ("AtariWrapper screen_size", 84),
    "env.grayscale": ("WarpFrame", True),
    "env.stack": ("frame_stack", 4),
    "env.max_episode_frames": ("*NoFrameskip-v4: max_num_frames_per_episode", 108_000),
    "network.name": ("CnnPolicy (NatureCNN)", "nature_cnn"),
    "network.hidden": ("NatureCNN features_dim", 512),
    "network.shared_trunk": ("CnnPolicy: one features extractor for pi and vf", True),
    "head.name": ("Categorical", "categorical"),
}

#: rl-baselines3-zoo's hyperparams/a2c.yml `atari`
ZOO_A2C_ATARI = {
    "env.num_envs": ("n_envs", 16),
    "algo.entropy_coeff": ("ent_coef", 0.01),
    "algo.critic_coeff": ("vf_coef", 0.25),
}

#: rl-zoo's VecNormalize (`normalize: true`) on observations and rewards
ZOO_NORMALIZE = {
    "env.normalize_observations": ("normalize: true (VecNormalize norm_obs)", True),
    "env.normalize_rewards": ("normalize: true (VecNormalize norm_reward)", True),
}

#: SB3's state-independent Gaussian (DiagGaussianDistribution with a learned log_std)
SB3_GAUSSIAN = {"head.name": ("DiagGaussianDistribution", "gaussian"), "head.sigma": ("learned log_std", "learned")}

#: CleanRL's ddpg_continuous_action.py: Args and its networks
CLEANRL_DDPG = {
    "algo.name": ("ddpg_continuous_action.py", "ddpg"),
    "env.num_envs": ("one env (SyncVectorEnv of 1)", 1),
    "optim.name": ("optim.Adam", "adam"),
    "optim.lr": ("learning_rate (q_optimizer)", 3e-4),
    "algo.actor_lr": ("learning_rate (actor_optimizer): optim.lr", None),
    "optim.eps": ("Adam's default eps", 1e-8),
    "optim.max_grad_norm": ("no gradient clipping", None),
    "algo.buffer_size": ("buffer_size", 1_000_000),
    "algo.gamma": ("gamma", 0.99),
    "algo.tau": ("tau", 0.005),
    "algo.batch_size": ("batch_size", 256),
    "algo.noise": ("torch.normal(0, action_scale * exploration_noise)", "gaussian"),
    "algo.noise_sigma": ("exploration_noise", 0.1),
    "algo.learning_starts": ("learning_starts", 25_000),
    "algo.init_random_frames": ("uniform random actions before learning_starts", 25_000),
    "algo.policy_frequency": ("policy_frequency", 2),
    "algo.updates_per_frame": ("one critic update per global_step", 1.0),
    "algo.delay_actor": ("target_actor", True),
    "algo.delay_value": ("qf1_target", True),
    "algo.loss_function": ("F.mse_loss", "l2"),
    "network.hidden": ("fc1, fc2: 256", [256, 256]),
    "network.activation": ("F.relu", "relu"),
    "network.init": ("PyTorch's nn.Linear init", "default"),
    "total_frames": ("total_timesteps", 1_000_000),
}

#: rl-baselines3-zoo's hyperparams/ddpg.yml Pendulum entry on SB3's DDPG defaults (its TD3, policy_delay 1)
ZOO_DDPG_PENDULUM = {
    "algo.name": ("DDPG", "ddpg"),
    "env.num_envs": ("one env", 1),
    "total_frames": ("n_timesteps", 20_000),
    "algo.gamma": ("gamma", 0.98),
    "algo.buffer_size": ("buffer_size", 200_000),
    "algo.learning_starts": ("learning_starts", 10_000),
    "algo.init_random_frames": ("random actions before learning_starts", 10_000),
    "algo.noise": ("noise_type: normal", "gaussian"),
    "algo.noise_sigma": ("noise_std", 0.1),
    "optim.lr": ("learning_rate", 1e-3),
    "network.hidden": ("net_arch=[400, 300]", [400, 300]),
    "network.activation": ("SB3's TD3 policy: nn.ReLU", "relu"),
    "algo.batch_size": ("DDPG batch_size", 256),
    "algo.tau": ("DDPG tau", 0.005),
    "algo.policy_frequency": ("DDPG: policy_delay=1", 1),
    "optim.max_grad_norm": ("no gradient clipping", None),
}

#: Karpathy's pg-pong.py (2016)
KARPATHY_PONG = {
    "algo.name": ("REINFORCE", "reinforce"),
    "algo.gamma": ("gamma", 0.99),
    "algo.reset_on_reward": ("discount_rewards: running_add = 0 at r != 0", True),
    "algo.baseline": ("no baseline", "none"),
    "algo.return_type": ("discounted reward-to-go", "reward_to_go"),
    "collector.episodes_per_batch": ("batch_size (episodes per update)", 10),
    "optim.name": ("RMSProp", "rmsprop"),
    "optim.lr": ("learning_rate", 1e-4),
    "optim.alpha": ("decay_rate", 0.99),
    "optim.eps": ("np.sqrt(rmsprop_cache) + 1e-5", 1e-5),
    "network.name": ("6400 -> H -> 1", "karpathy"),
    "network.hidden": ("H", 200),
    "head.name": ("sigmoid probability of UP", "bernoulli"),
    "env.action_subset": ("actions 2 (UP) and 3 (DOWN)", [3, 2]),
}


@dataclass
class Recipe:
    """A recipe file, how to compose it, its source's values and its deliberate differences
    (key: the source's name for it and its value), stated in the file ``stated_in``."""

    file: str
    overrides: tuple[str, ...]
    source: dict
    deliberate: dict = field(default_factory=dict)
    stated_in: str | None = None  # default: file


PPO_ATARI_DIFFERENCES = {"total_frames": ("total_timesteps", 10_000_000)}
A2C_ATARI_DIFFERENCES = {
    "optim.name": ("RMSpropTFLike", "rmsprop_tf_like"),
    "total_frames": ("n_timesteps", 10_000_000),
}
PONG = {"env.game": ("env_id PongNoFrameskip-v4", "Pong")}

RECIPES = {
    "ppo_atari": Recipe("ppo_atari", ("algo=ppo", "env=atari"), CLEANRL_PPO_ATARI, PPO_ATARI_DIFFERENCES),
    "ppo_pong": Recipe("ppo_pong", ("algo=ppo", "env=pong"), {**CLEANRL_PPO_ATARI, **PONG}, PPO_ATARI_DIFFERENCES, "ppo_atari"),
    "a2c_atari": Recipe(
        "a2c_atari",
        ("algo=a2c", "env=atari"),
        {**SB3_A2C, **SB3_ATARI, **ZOO_A2C_ATARI},
        A2C_ATARI_DIFFERENCES,
    ),
    "a2c_pong": Recipe(
        "a2c_pong",
        ("algo=a2c", "env=pong"),
        {**SB3_A2C, **SB3_ATARI, **ZOO_A2C_ATARI, **PONG},
        A2C_ATARI_DIFFERENCES,
        "a2c_atari",
    ),
    "a2c_cartpole": Recipe(
        "a2c_cartpole",
        ("algo=a2c", "env=cartpole"),
        {
            **SB3_A2C,
            **SB3_MLP_POLICY,
            "head.name": ("Categorical", "categorical"),
            "env.id": ("CartPole-v1", "CartPole-v1"),
            "env.num_envs": ("rl-zoo n_envs", 8),
            "total_frames": ("rl-zoo n_timesteps", 500_000),
        },
    ),
    "a2c_inverted_pendulum": Recipe(
        "a2c_inverted_pendulum",
        ("algo=a2c", "env=inverted_pendulum"),
        {
            **SB3_A2C,
            **SB3_MLP_POLICY,
            **ZOO_NORMALIZE,
            **SB3_GAUSSIAN,
            "head.init_sigma": ("log_std_init=0", 1.0),
            "env.reward_norm_gamma": ("VecNormalize gamma = the algo's gamma", 0.99),
        },
        {
            "env.num_envs": ("rl-zoo n_envs", 1),
            "total_frames": ("rl-zoo n_timesteps", 1_000_000),
            "env.id": ("InvertedPendulum-v3", "InvertedPendulum-v3"),
            "head.clip": ("only the env's action is clipped", False),
        },
    ),
    "ppo_cartpole": Recipe(
        "ppo_cartpole",
        ("algo=ppo", "env=cartpole"),
        {
            **SB3_PPO,
            **SB3_MLP_POLICY,
            "head.name": ("Categorical", "categorical"),
            "env.num_envs": ("n_envs", 8),
            "total_frames": ("n_timesteps", 100_000),
            "collector.steps_per_env": ("n_steps", 32),
            "algo.minibatch_size": ("batch_size", 256),
            "algo.lmbda": ("gae_lambda", 0.8),
            "algo.gamma": ("gamma", 0.98),
            "algo.epochs": ("n_epochs", 20),
            "algo.entropy_coeff": ("ent_coef", 0.0),
            "optim.lr": ("learning_rate: lin_0.001", 1e-3),
            "optim.anneal_lr": ("learning_rate: lin_ (to 0 at n_timesteps)", True),
            "optim.anneal_frames": ("n_timesteps (null: total_frames)", None),
        },
        {"algo.clip_epsilon": ("clip_range: lin_0.2 (annealed)", "lin_0.2")},
    ),
    "ppo_halfcheetah": Recipe(
        "ppo_halfcheetah",
        ("algo=ppo", "env=halfcheetah"),
        {
            **SB3_PPO,
            **ZOO_NORMALIZE,
            **SB3_GAUSSIAN,
            "env.num_envs": ("n_envs", 1),
            "total_frames": ("n_timesteps", 1_000_000),
            "collector.steps_per_env": ("n_steps", 512),
            "algo.minibatch_size": ("batch_size", 64),
            "algo.gamma": ("gamma", 0.98),
            "env.reward_norm_gamma": ("VecNormalize gamma = the algo's gamma", 0.98),
            "optim.lr": ("learning_rate", 2.0633e-05),
            "optim.anneal_lr": ("learning_rate: a constant", False),
            "algo.entropy_coeff": ("ent_coef", 0.000401762),
            "algo.clip_epsilon": ("clip_range", 0.1),
            "algo.epochs": ("n_epochs", 20),
            "algo.lmbda": ("gae_lambda", 0.92),
            "optim.max_grad_norm": ("max_grad_norm", 0.8),
            "algo.critic_coeff": ("vf_coef", 0.58096),
            "head.init_sigma": ("log_std_init=-2", math.exp(-2)),
            "network.name": ("MlpPolicy", "mlp"),
            "network.init": ("ortho_init=False", "default"),
            "network.activation": ("activation_fn=nn.ReLU", "relu"),
            "network.hidden": ("net_arch pi=[256, 256], vf=[256, 256]", [256, 256]),
            "network.shared_trunk": ("separate pi and vf networks", False),
        },
        {
            "env.id": ("HalfCheetah-v3", "HalfCheetah-v3"),
            "head.clip": ("only the env's action is clipped", False),
        },
    ),
    "ddpg_halfcheetah": Recipe(
        "ddpg_halfcheetah", ("algo=ddpg", "env=halfcheetah"), CLEANRL_DDPG, {"env.id": ("HalfCheetah-v4", "HalfCheetah-v4")}
    ),
    "ddpg_hopper": Recipe("ddpg_hopper", ("algo=ddpg", "env=hopper"), CLEANRL_DDPG, {"env.id": ("Hopper-v4", "Hopper-v4")}),
    "ddpg_inverted_pendulum": Recipe(
        "ddpg_inverted_pendulum",
        ("algo=ddpg", "env=inverted_pendulum"),
        {k: v for k, v in CLEANRL_DDPG.items() if k not in ("algo.learning_starts", "algo.init_random_frames", "total_frames")},
        {
            "algo.learning_starts": ("learning_starts", 25_000),
            "algo.init_random_frames": ("uniform random actions before learning_starts", 25_000),
            "total_frames": ("total_timesteps", 1_000_000),
            "env.id": ("InvertedPendulum-v4", "InvertedPendulum-v4"),
        },
    ),
    "ddpg_pendulum": Recipe(
        "ddpg_pendulum",
        ("algo=ddpg", "env=pendulum"),
        ZOO_DDPG_PENDULUM,
        {"algo.updates_per_frame": ("train_freq [1, episode], gradient_steps -1: at each episode's end", "per_episode")},
    ),
    "reinforce_pong": Recipe(
        "reinforce_pong",
        ("algo=reinforce", "env=pong"),
        KARPATHY_PONG,
        {
            "env.id": ("Pong-v0 (frame skip 2-4 drawn per step)", "Pong-v0"),
            "total_frames": ("runs until stopped", None),
            "collector.frames_per_batch": ("no counterpart: ours", None),
            "algo.standardize": ("discounted_epr -= mean; /= std, per episode", "per_episode"),
        },
    ),
}

#: keys a recipe may set that no source has: our evaluation, checkpoints and run bookkeeping
OURS = ("eval.", "checkpoint.", "logger.", "env.name", "env.solved_reward")
#: keys set to null only to clear another group's choice (env=pong's RMSprop decay under Adam, its Karpathy action subset)
CLEARED = ("optim.alpha", "env.action_subset")


def _same(actual, expected) -> bool:
    if isinstance(expected, float) and isinstance(actual, (int, float)) and not isinstance(actual, bool):
        return math.isclose(actual, expected, rel_tol=1e-9)
    return actual == expected


def _composed(recipe: Recipe):
    return OmegaConf.to_container(compose_cfg(*recipe.overrides), resolve=True)


def _get(config: dict, key: str):
    value = config
    for part in key.split("."):
        value = value[part]
    return value


def _file_keys(name: str) -> dict:
    """The leaf keys the recipe file sets (not its defaults list)."""
    data = yaml.safe_load((CONF / "tuned" / f"{name}.yaml").read_text())
    data.pop("defaults", None)
    keys = {}

    def walk(node, prefix):
        for key, value in node.items():
            path = f"{prefix}{key}"
            if isinstance(value, dict):
                walk(value, f"{path}.")
            else:
                keys[path] = value

    walk(data, "")
    return keys


def test_every_recipe_file_has_a_table():
    files = {path.stem for path in (CONF / "tuned").glob("*.yaml")}
    assert files == set(RECIPES)


@pytest.mark.parametrize("name", sorted(RECIPES))
def test_recipe_holds_its_sources_values(name):
    recipe = RECIPES[name]
    config = _composed(recipe)
    wrong = [
        f"{key} = {_get(config, key)!r}, the source's {field_name} is {value!r}"
        for key, (field_name, value) in recipe.source.items()
        if not _same(_get(config, key), value)
    ]
    assert not wrong, f"{name}: " + "; ".join(wrong)


@pytest.mark.parametrize("name", sorted(RECIPES))
def test_recipe_sets_nothing_its_table_does_not_account_for(name):
    recipe = RECIPES[name]
    unaccounted = [
        key
        for key, value in _file_keys(name).items()
        if key not in recipe.source
        and key not in recipe.deliberate
        and not key.startswith(OURS)
        and not (key in CLEARED and value is None)
    ]
    assert not unaccounted, (
        f"{name}.yaml sets {unaccounted}, which neither its source's table nor its deliberate differences hold"
    )


@pytest.mark.parametrize("name", sorted(RECIPES))
def test_deliberate_differences_are_stated_and_real(name):
    recipe = RECIPES[name]
    text = (CONF / "tuned" / f"{recipe.stated_in or recipe.file}.yaml").read_text()
    comments = [line for line in text.splitlines() if line.lstrip().startswith("#")]
    start = next((i for i, line in enumerate(comments) if "Deliberate differences" in line), None)
    if not recipe.deliberate:
        assert start is None or "none" in comments[start], f"{name}: differences stated but none in the table"
        return
    assert start is not None, f"{recipe.stated_in or name}.yaml states no 'Deliberate differences'"
    stated = "\n".join(comments[start:])
    config = _composed(recipe)
    for key, (field_name, value) in recipe.deliberate.items():
        assert f"- {key}:" in stated, f"{name}: the deliberate difference {key} (source: {field_name} = {value!r}) is not stated"
        assert not _same(_get(config, key), value), f"{name}: {key} is listed as a difference but equals the source's {value!r}"

"""Schema of the ``algo`` group, one per ``algo.name`` (``reinforce``, ``a2c``, ``online_ac``,
``qac``, ``ppo``, ``ddpg``); the schema language is :mod:`pg_modules.app.config`'s.

The cross-field rules pair each algorithm with what it needs elsewhere: REINFORCE whole
episodes (``collector.mode=episodes``), PPO fixed-size rollouts no smaller than a minibatch,
DDPG a continuous action space, ``network=mlp`` without a shared trunk, step batches, and a
replay buffer larger than its warm-up.

Example:
    >>> from tests.helpers import compose_cfg
    >>> from pg_modules.app.config import ConfigError
    >>> try:
    ...     ALGO.check(compose_cfg("algo=ddpg", "env=cartpole"))
    ... except ConfigError as error:
    ...     print(error)
    algo.name = 'ddpg': DPG needs a continuous action space; env=cartpole has discrete actions
"""

from __future__ import annotations

from pg_modules.advantages import BASELINES
from pg_modules.app.algorithms.factory import ALGOS, CRITIC_TARGETS, ESTIMATORS, RETURN_TYPES
from pg_modules.app.config import Bool, Choice, Int, Options, Real, Schema, Str, fail
from pg_modules.modules import NOISES

__all__ = ["ALGO", "LOSS_TYPES", "BUFFER_STORAGES", "BUFFER_ON_RESUME"]

LOSS_TYPES = ("l2", "l1", "smooth_l1")
#: ``algo.buffer_storage`` (as :data:`pg_modules.app.trainers.off_policy.BUFFER_STORAGES`)
BUFFER_STORAGES = ("memory", "disk")
#: ``algo.buffer_on_resume``: a saved replay buffer that fails its checks refuses the resume
#: (``verify``), or the run goes on with an empty buffer (``refill``); a sound one loads either way
BUFFER_ON_RESUME = ("verify", "refill")

_GAMMA = Real("gamma", 0.0, 1.0)
#: the on-policy losses' common keys
_LOSS = (
    _GAMMA,
    Real("entropy_coeff", 0.0),
    Real("critic_coeff", 0.0),
    Choice("loss_critic_type", LOSS_TYPES),
    Bool("separate_losses"),
)
#: the advantage actor-critics' estimator keys
_ESTIMATOR = (
    Choice("estimator", tuple(ESTIMATORS)),
    Real("lmbda", 0.0, 1.0),
    Int("nstep", 1),
    Choice("critic_target", CRITIC_TARGETS),
)


def _needs_mode(algo, mode, why):
    def rule(cfg):
        if cfg.collector.mode != mode:
            fail("collector.mode", cfg.collector.mode, f"algo={algo} {why}")

    rule.__name__ = f"_{algo}_needs_{mode}"
    return rule


def _minibatch_fits(cfg):
    from pg_modules.app.trainers.collectors import frames_per_batch

    batch = frames_per_batch(cfg.collector, cfg.env.num_envs * cfg.collector.steps_per_env)
    if cfg.algo.minibatch_size > batch:
        workers = " x collector.workers" if batch != cfg.env.num_envs * cfg.collector.steps_per_env else ""
        fail(
            "algo.minibatch_size",
            cfg.algo.minibatch_size,
            f"must be at most the batch, env.num_envs x collector.steps_per_env{workers} = {batch}",
        )


def _online(cfg):
    """algo=online_ac: one update after every env step (longer rollouts are algo=a2c)."""
    if cfg.collector.mode != "steps":
        fail("collector.mode", cfg.collector.mode, "algo=online_ac updates after every env step: use collector.mode=steps")
    if cfg.collector.steps_per_env != 1:
        fail(
            "collector.steps_per_env",
            cfg.collector.steps_per_env,
            "algo=online_ac updates after every env step: use 1 (algo=a2c for longer rollouts)",
        )


def _nstep_within_rollout(cfg):
    """estimator=nstep: the n steps fit in a rollout (beyond it the return bootstraps early)."""
    if cfg.algo.estimator == "nstep" and cfg.collector.mode == "steps" and cfg.algo.nstep > cfg.collector.steps_per_env:
        fail(
            "algo.nstep",
            cfg.algo.nstep,
            f"must be at most collector.steps_per_env = {cfg.collector.steps_per_env} (a rollout cuts longer returns short)",
        )


def _ddpg_pairings(cfg):
    """algo=ddpg: continuous actions, two vector-input networks, step batches."""
    if cfg.env.action_space != "continuous":
        fail("algo.name", cfg.algo.name, f"DPG needs a continuous action space; env={cfg.env.name} has discrete actions")
    if cfg.network.name != "mlp":
        fail("network.name", cfg.network.name, "algo=ddpg's Q(s, a) concatenates observation and action: use network=mlp")
    if cfg.network.shared_trunk is not False:
        fail("network.shared_trunk", cfg.network.shared_trunk, "algo=ddpg trains separate actor and critic networks: use false")
    if cfg.collector.mode != "steps":
        fail("collector.mode", cfg.collector.mode, "algo=ddpg collects env.num_envs x steps_per_env frames per batch: use steps")


def _ddpg_buffer_dir(cfg):
    """algo.buffer_dir: a folder the disk buffer can write (only algo.buffer_storage=disk reads it)."""
    from pg_modules.app.run_folder import folder_problem

    folder = cfg.algo.buffer_dir
    if folder is None:
        return
    if cfg.algo.buffer_storage != "disk":
        fail("algo.buffer_dir", folder, "is the disk buffer's folder: use it with algo.buffer_storage=disk, or null")
    problem = folder_problem(folder)
    if problem is not None:
        fail("algo.buffer_dir", folder, problem)


def _ddpg_buffer_and_noise(cfg):
    algo = cfg.algo
    if algo.learning_starts >= algo.buffer_size:
        fail("algo.learning_starts", algo.learning_starts, f"must be below algo.buffer_size = {algo.buffer_size}")
    if algo.noise == "ou" and algo.noise_sigma_end is not None and algo.noise_sigma_end > algo.noise_sigma:
        fail(
            "algo.noise_sigma_end",
            algo.noise_sigma_end,
            f"noise=ou anneals down: must be at most algo.noise_sigma = {algo.noise_sigma}",
        )


_A2C = Schema("algo", (*_LOSS, *_ESTIMATOR), (_nstep_within_rollout,))
ALGO = Options(
    "algo",
    "name",
    {
        "reinforce": Schema(
            "algo",
            (
                *_LOSS,
                Choice("return_type", RETURN_TYPES),
                Bool("reset_on_reward"),
                Choice("baseline", BASELINES),
                Real("running_mean_decay", 0.0, 1.0, high_open=True),
                Bool("standardize"),
            ),
            (_needs_mode("reinforce", "episodes", "needs whole episodes: use collector.mode=episodes"),),
        ),
        "a2c": _A2C,
        "online_ac": Schema("algo", _A2C.fields, (_online, *_A2C.rules)),
        "qac": Schema("algo", _LOSS),
        "ppo": Schema(
            "algo",
            (
                *_LOSS,
                *_ESTIMATOR,
                Real("clip_epsilon", 0.0, 1.0, low_open=True, high_open=True),
                Real("clip_value", 0.0, low_open=True, optional=True),
                Bool("normalize_advantage"),
                Int("epochs", 1),
                Int("minibatch_size", 1),
            ),
            (
                _needs_mode("ppo", "steps", "draws minibatches from fixed-size rollouts: use collector.mode=steps"),
                _minibatch_fits,
                _nstep_within_rollout,
            ),
        ),
        "ddpg": Schema(
            "algo",
            (
                _GAMMA,
                Real("tau", 0.0, 1.0, low_open=True),
                Choice("loss_function", LOSS_TYPES),
                Bool("delay_actor"),
                Bool("delay_value"),
                Real("actor_lr", 0.0, low_open=True, optional=True),
                Int("batch_size", 1),
                Int("buffer_size", 1),
                Choice("buffer_storage", BUFFER_STORAGES),
                Str("buffer_dir", optional=True, allowed="must be a folder path or null"),
                Bool("save_buffer"),
                Choice("buffer_on_resume", BUFFER_ON_RESUME),
                Int("init_random_frames", 0),
                Int("learning_starts", 0),
                Real("updates_per_frame", 0.0, low_open=True),
                Int("policy_frequency", 1, optional=True, if_present=True),
                Choice("noise", NOISES),
                Real("noise_sigma", 0.0),
                Real("noise_sigma_end", 0.0, optional=True),
                Int("noise_annealing_frames", 0),
                Real("ou_theta", 0.0, low_open=True),
                Real("ou_dt", 0.0, low_open=True),
            ),
            (_ddpg_pairings, _ddpg_buffer_and_noise, _ddpg_buffer_dir),
        ),
    },
)
assert tuple(ALGO.options) == ALGOS

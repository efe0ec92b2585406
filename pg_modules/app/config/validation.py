"""The one validator of a composed config: every group's schema, in order.

Example:
    >>> from hydra import compose, initialize_config_dir
    >>> from pg_modules.app.config import CONF_DIR, ConfigError
    >>> with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
    ...     cfg = compose("config", overrides=["seed=-1"])
    >>> try:
    ...     validate(cfg)
    ... except ConfigError as error:
    ...     print(error)
    seed = -1: must be an integer in [0, 4294967295]
"""

from __future__ import annotations

from omegaconf import DictConfig, open_dict

from pg_modules.app.algorithms import ALGO
from pg_modules.app.config.fields import Options, Schema
from pg_modules.app.schemas.env import ENV
from pg_modules.app.schemas.network import HEAD, NETWORK
from pg_modules.app.schemas.run import BUDGET, CHECKPOINT, COLLECTOR, EVAL, LOGGER, OPTIM, RESUME, RUN

__all__ = ["schemas", "validate"]


def schemas() -> tuple[Schema | Options, ...]:
    """The run config's schemas in the order :func:`validate` checks them.

    Returns:
        The top-level keys, the collector, evaluation, checkpoint and logger; the env (the algo's
        rules use ``env.num_envs``), the algo, network, head, optimizer, the budget against a batch;
        last the resume checkpoint (the only check that reads a file).
    """
    return (RUN, COLLECTOR, EVAL, CHECKPOINT, LOGGER, ENV, ALGO, NETWORK, HEAD, OPTIM, BUDGET, RESUME)


def validate(cfg: DictConfig, extra: tuple[Schema | Options, ...] = ()) -> None:
    """Raise :class:`~pg_modules.app.config.fields.ConfigError` on the first invalid field of a config.

    Args:
        cfg: a composed run config (``conf/config.yaml``), or a tool's config on top of it.
        extra: the schemas of a tool's own top-level groups (``diagnostics``), checked after the
            run config's; the run config's checks see ``cfg`` without those groups.

    Example:
        >>> from hydra import compose, initialize_config_dir
        >>> from pg_modules.app.config import CONF_DIR, ConfigError, Int, Schema
        >>> with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        ...     cfg = compose("config", overrides=["algo=ppo"])
        >>> validate(cfg)
        >>> with open_dict(cfg):
        ...     cfg.tool = {"repeats": 0}
        >>> try:
        ...     validate(cfg, extra=(Schema("tool", (Int("repeats", 1),)),))
        ... except ConfigError as error:
        ...     print(error)
        tool.repeats = 0: must be an integer >= 1
    """
    run_cfg = cfg
    if extra:
        run_cfg = cfg.copy()
        with open_dict(run_cfg):  # the run config's keys, without the tool's own groups
            for schema in extra:
                run_cfg.pop(schema.group.split(".")[0], None)
    for schema in schemas():
        schema.check(run_cfg)
    for schema in extra:
        schema.check(cfg)

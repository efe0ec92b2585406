"""Validation of a composed run config, before anything expensive is built.

Each config group declares its keys in a schema next to the code it configures
(:mod:`pg_modules.app.schemas`), written in the schema language of :mod:`~pg_modules.app.config.fields`
(re-exported here: ``from pg_modules.app.config import Int, Schema, ConfigError``).
:func:`~pg_modules.app.config.validation.validate` walks the schemas;
:mod:`~pg_modules.app.config.command_line` checks a command line's overrides before Hydra runs.

Example:
    >>> from omegaconf import OmegaConf
    >>> try:
    ...     Schema("eval", (Int("episodes", 1),)).check(OmegaConf.create({"eval": {"episodes": 0}}))
    ... except ConfigError as error:
    ...     print(error)
    eval.episodes = 0: must be an integer >= 1
    >>> (CONF_DIR / "config.yaml").is_file()
    True
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

from pg_modules.app.config import fields
from pg_modules.app.config.fields import *  # noqa: F403  (the schema language, re-exported)

__all__ = ["CONF_DIR", *fields.__all__]

#: the Hydra configs: ``conf/`` of the checkout, which the wheel ships as the package
#: ``pg_modules.conf`` (an editable install maps that package onto ``conf/`` itself)
CONF_DIR = Path(str(importlib.resources.files("pg_modules.conf")))

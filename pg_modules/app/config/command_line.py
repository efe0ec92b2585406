"""A command line's overrides, checked before Hydra runs: one line for what Hydra or the schemas refuse.

Hydra itself rejects unknown group options (``env=foo`` lists the choices) and unknown keys (the
config is in struct mode) while composing, in multi-line messages; :func:`hydra_error_line` makes
one line of those errors, and :func:`override_error` checks a command line's overrides that way.

Example:
    >>> from pg_modules.app.config import CONF_DIR
    >>> print(override_error(["algo.gama=0.9"], CONF_DIR))
    config error: algo.gama = 0.9: is not a key of this config (Key 'gama' is not in struct)
"""

from __future__ import annotations

import re
from pathlib import Path

import yaml
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import ChoiceSweep
from hydra.errors import HydraException

from pg_modules.app.config.fields import ConfigError
from pg_modules.app.config.validation import validate
from pg_modules.app.run_folder import first_line, folder_problem

__all__ = ["REQUIRED_GROUPS", "HYDRA_FOLDER_KEYS", "hydra_error_line", "override_error"]

#: the config groups every run has one option of (``~tuned`` is allowed: no recipe)
REQUIRED_GROUPS = ("network", "head", "optim", "collector", "logger", "algo", "env")
#: the run's folders Hydra creates before the run starts
HYDRA_FOLDER_KEYS = ("hydra.run.dir", "hydra.sweep.dir")


def hydra_error_line(error: BaseException) -> str:
    """One line from a Hydra composition or override error.

    Args:
        error: what Hydra raised; its messages span lines (the choices of an unknown option,
            ``full_key``/``object_type`` of an unknown key).

    Returns:
        The one line.

    Example:
        >>> from hydra import compose, initialize_config_dir
        >>> from pg_modules.app.config import CONF_DIR
        >>> def compose_cfg(*overrides):
        ...     with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        ...         return compose("config", overrides=list(overrides))
        >>> try:
        ...     compose_cfg("algo.gama=0.9")
        ... except Exception as error:
        ...     print(hydra_error_line(error))
        algo.gama = 0.9: is not a key of this config (Key 'gama' is not in struct)
        >>> try:
        ...     compose_cfg("env=doom")
        ... except Exception as error:
        ...     print(hydra_error_line(error))
        env=doom: no such option; env is one of atari, cartpole, halfcheetah, hopper, inverted_pendulum, pendulum, pong
    """

    text = str(error)
    cause = error.__cause__
    while cause is not None:  # an unknown key: omegaconf's "not in struct" is the cause
        if str(cause) not in ("", "None"):  # (antlr's parse errors print as None)
            text += "\n" + str(cause)
        cause = cause.__cause__
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    missing = re.search(r"Could not find '([^']+)/([^'/]+)'", text)
    if missing:
        group, option = missing.groups()
        options = re.search(r"Available options in '[^']+':\n((?:\t.*\n?)+)", text)
        listed = ", ".join(line.strip() for line in options.group(1).splitlines() if line.strip()) if options else ""
        return f"{group}={option}: no such option" + (f"; {group} is one of {listed}" if listed else "")
    key = re.search(r"Could not override '([^']+)'", text)
    if key and "not in struct" in text:
        reason = next(line for line in lines if "not in struct" in line)
        value = re.search(r"use \+" + re.escape(key.group(1)) + r"=(.*)", text)
        shown = f" = {value.group(1).strip()}" if value else ""
        return f"{key.group(1)}{shown}: is not a key of this config ({reason})"
    return "; ".join(
        line
        for line in lines
        if not line.startswith(("full_key:", "object_type=", "Set the environment", "See https://hydra.cc"))
    )


def _parse_problem(override: str, error: BaseException) -> str:
    """What is wrong with an override Hydra cannot parse, in one line."""
    if "=" not in override and not override.startswith("~"):
        return "not a Hydra override: give key=value (e.g. algo=ppo)"
    if not override.isascii():
        key, _, value = override.partition("=")
        return f"not a Hydra override: a value with non-ASCII characters needs quotes, {key}='{value}'"
    return f"not a Hydra override ({hydra_error_line(error)})"


def _options_with_key(config_dir, group: str, key: str) -> list[str]:
    """The options of config group ``group`` whose yaml sets ``group.key`` (for an unknown key's hint)."""
    found = []
    for path in sorted(Path(config_dir, group).glob("*.yaml")):
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError):
            continue
        node = data.get(group, data) if isinstance(data, dict) else {}
        if isinstance(node, dict) and key in node:
            found.append(path.stem)
    return found


def override_error(argv, config_dir, config_name: str = "config") -> str | None:
    """The one line of a command line Hydra would refuse or :func:`~pg_modules.app.config.validation.validate` refuses.

    Refused: an unknown key or option, a malformed override, a group removed with ``~``, an
    unknown ``tuned`` recipe, a run or sweep folder that cannot be written, a bad value. With
    ``-m``, every value of each swept key is composed and validated (the other keys at their first
    value). Other flags (``--cfg``, ``--help``, ...) are left to Hydra. For a script's ``__main__``
    to print and exit 2 before ``hydra.main`` prints Hydra's multi-line message or creates a folder.

    Args:
        argv: the command line's arguments (``sys.argv[1:]``).
        config_dir: the Hydra config folder.
        config_name: the primary config.

    Returns:
        ``"config error: ..."``, or ``None`` where the command line is fine (or left to Hydra).

    Example:
        >>> from pg_modules.app.config import CONF_DIR
        >>> print(override_error(["algo=ppo", "seed=[1"], CONF_DIR))
        config error: seed=[1: not a Hydra override (no viable alternative at input '[1')
        >>> print(override_error(["-m", "algo=ppo,sac"], CONF_DIR))
        config error: algo=sac: no such option; algo is one of a2c, ddpg, online_ac, ppo, qac, reinforce
        >>> override_error(["algo=ppo", "seed=3"], CONF_DIR) is None
        True
    """
    flags = [arg for arg in argv if arg.startswith("-")]
    if any(flag not in ("-m", "--multirun") for flag in flags) or GlobalHydra.instance().is_initialized():
        return None  # Hydra's own flags; or inside a Hydra app already
    multirun = bool(flags)
    parser = OverridesParser.create()
    plain: list[str] = []  # the overrides to compose, sweeps at their first value
    sweeps: list[tuple[int, list[str]]] = []  # (index in plain, each value's override)
    for text in (arg for arg in argv if not arg.startswith("-")):
        try:  # a malformed one: Hydra's parse error does not say which
            override = parser.parse_override(text)
        except HydraException as error:  # parse_override raises the plain HydraException
            return f"config error: {text}: {_parse_problem(text, error)}"
        key = override.key_or_group
        if key.startswith(("hydra.", "hydra/")):
            if key in HYDRA_FOLDER_KEYS and key == ("hydra.sweep.dir" if multirun else "hydra.run.dir"):
                value = override.value()
                problem = folder_problem(None if isinstance(value, (list, dict)) else value)
                if problem is not None:
                    return f"config error: {key} = {value!r}: {problem}"
            continue  # the launcher's and Hydra's keys are not compose overrides
        if key in REQUIRED_GROUPS and (override.is_delete() or override.value() is None):
            return f"config error: {text}: every run needs one {key} option: choose one with {key}=<name>"
        if key == "tuned" and not override.is_delete() and not override.is_sweep_override():
            recipes = sorted(p.stem for p in Path(config_dir, "tuned").glob("*.yaml"))
            if str(override.value()) not in recipes:  # (null too: ~tuned goes without a recipe)
                return f"config error: {text}: no such recipe; tuned is one of {', '.join(recipes)} (~tuned: none)"
        if multirun and override.is_sweep_override():
            if not isinstance(override.value(), ChoiceSweep):
                continue  # range()/interval(): left to Hydra
            element = override.get_key_element()
            values = [f"{element}={value}" for value in override.sweep_string_iterator()]
            sweeps.append((len(plain), values))
            plain.append(values[0])
        else:
            plain.append(text)
    combos = [plain] + [plain[:i] + [value] + plain[i + 1 :] for i, values in sweeps for value in values[1:]]
    for combo in combos:
        try:
            with initialize_config_dir(config_dir=str(config_dir), version_base=None):
                cfg = compose(config_name, overrides=combo)
            validate(cfg)  # before Hydra makes a run folder (and, in a sweep, before the first job)
        except ConfigError as error:
            return f"config error: {error}" + (f" (in the sweep's job {' '.join(combo)})" if multirun else "")
        except ValueError as error:  # Hydra's own for a group set to null, say
            return f"config error: {first_line(error)}"
        except HydraException as error:
            line = hydra_error_line(error)
            unknown = re.match(r"([\w-]+)\.([\w-]+)( = .*)?: is not a key of this config", line)
            if unknown:
                group, key = unknown.group(1), unknown.group(2)
                options = _options_with_key(config_dir, group, key)
                if options:
                    line += f"; {group}.{key} is a key of {group}={', '.join(options)}"
            return f"config error: {line}"
    return None

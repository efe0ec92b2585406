"""Validation of a composed run config, before anything expensive is built.

Each config group declares its keys in a schema next to the code it configures:

* ``pg_modules/app/schemas/run.py``: the top-level keys (``seed``, ``device``, ...), ``eval``,
  ``checkpoint``, ``collector``, ``logger``, ``optim`` and ``resume`` (the checkpoint is opened and
  its algo/env/network/head/optim compared here, before any env is built);
* ``pg_modules/app/schemas/env.py``: ``env``, one schema per ``env.backend``;
* ``pg_modules/app/schemas/algo.py``: ``algo``, one schema per ``algo.name``;
* ``pg_modules/app/schemas/network.py``: ``network`` (per ``network.name``) and ``head`` (per ``head.name``).

A schema is data: :class:`Field` entries (type, range or choices, null allowed, key optional)
plus the group's cross-field rules (functions of the whole config); :class:`Options` picks an
option's :class:`Schema` by the group's name key and refuses keys that option does not declare
(``+algo.gama=0.9`` gets past Hydra's struct mode). :func:`validate` just walks :func:`schemas`,
and every failure is a :class:`ConfigError` with one line ``field = value: what is allowed``.

Why not Hydra structured configs (dataclasses in the ConfigStore, as BenchMARL's): Hydra would
then type-check while composing, in its own multi-line message from inside Hydra's code, and
could not express the ranges, choices and cross-group rules (a head that suits the env's
action space, PPO's minibatch within the batch); these schemas keep every check in one place per
group and one line ``field = value: allowed`` for each, raised before any env or network exists.

Hydra itself rejects unknown group options (``env=foo`` lists the choices) and unknown keys
(the config is in struct mode) while composing; :func:`hydra_error_line` makes one line of
those errors, and :func:`override_error` checks a command line's overrides that way.

Example:
    >>> from omegaconf import OmegaConf
    >>> try:
    ...     check_range(OmegaConf.create({"algo": {"gamma": 1.5}}), "algo.gamma", 0.0, 1.0)
    ... except ConfigError as error:
    ...     print(error)
    algo.gamma = 1.5: must be a number in [0.0, 1.0]
"""

from __future__ import annotations

import importlib.resources
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from numbers import Real as _RealNumber
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

from pg_modules.app.run_folder import first_line, folder_problem

__all__ = [
    "CONF_DIR",
    "ConfigError",
    "validate",
    "check_range",
    "check_int",
    "check_choice",
    "check_bool",
    "check_str",
    "check_logger",
    "check_video",
    "Field",
    "Int",
    "Real",
    "Bool",
    "Choice",
    "Str",
    "IntList",
    "Schema",
    "Options",
    "refuse_unknown_keys",
    "schemas",
    "hydra_error_line",
    "override_error",
]

#: numpy's seeds (``np.random.seed``) are below 2**32
MAX_SEED = 2**32 - 1
#: the Hydra configs: ``conf/`` of the checkout, which the wheel ships as the package
#: ``pg_modules.conf`` (an editable install maps that package onto ``conf/`` itself)
CONF_DIR = Path(str(importlib.resources.files("pg_modules.conf")))


class ConfigError(ValueError):
    """A config value that is out of range, of the wrong type, or impossible with another."""


def _get(cfg, field):
    return OmegaConf.select(cfg, field, throw_on_missing=True)


def _fail(field, value, allowed):
    if isinstance(value, (DictConfig, ListConfig)):
        value = OmegaConf.to_container(value)
    raise ConfigError(f"{field} = {value!r}: {allowed}")


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def check_range(cfg, field, low=-math.inf, high=math.inf, *, low_open=False, high_open=False, optional=False):
    """``field`` is a real number within [low, high] (ends open when asked)."""
    value = _get(cfg, field)
    if value is None and optional:
        return
    if high == math.inf:  # no upper bound: infinity is never a usable value
        allowed = "must be a finite number" + ("" if low == -math.inf else f" {'>' if low_open else '>='} {low}")
    else:
        lo, hi = ("(" if low_open else "["), (")" if high_open else "]")
        allowed = f"must be a number in {lo}{low}, {high}{hi}"
    allowed += " or null" if optional else ""
    if isinstance(value, bool) or not isinstance(value, _RealNumber) or not math.isfinite(value):
        _fail(field, value, allowed)
    if value < low or value > high or (low_open and value == low) or (high_open and value == high):
        _fail(field, value, allowed)


def check_int(cfg, field, minimum=0, maximum=None, *, optional=False):
    """``field`` is an integer >= ``minimum`` (and <= ``maximum``; null too where ``optional``).

    Example:
        >>> from omegaconf import OmegaConf
        >>> try:
        ...     check_int(OmegaConf.create({"seed": 2**32}), "seed", 0, MAX_SEED)
        ... except ConfigError as error:
        ...     print(error)
        seed = 4294967296: must be an integer in [0, 4294967295]
    """
    value = _get(cfg, field)
    if value is None and optional:
        return
    allowed = f"must be an integer >= {minimum}" if maximum is None else f"must be an integer in [{minimum}, {maximum}]"
    if not _is_int(value) or value < minimum or (maximum is not None and value > maximum):
        _fail(field, value, allowed + (" or null" if optional else ""))


def check_choice(cfg, field, choices):
    value = _get(cfg, field)
    if isinstance(value, (DictConfig, ListConfig)) or isinstance(value, bool) or value not in choices:
        _fail(field, value, f"must be one of {', '.join(map(str, choices))}")


def check_bool(cfg, field):
    value = _get(cfg, field)
    if not isinstance(value, bool):
        _fail(field, value, "must be true or false")


def check_str(cfg, field, *, optional=False, allowed="must be a string"):
    """``field`` is a non-empty string (or null where ``optional``)."""
    value = _get(cfg, field)
    if value is None and optional:
        return
    if not isinstance(value, str) or not value:
        _fail(field, value, allowed + (" or null" if optional and "null" not in allowed else ""))


# --- the schema language ---------------------------------------------------------------------


@dataclass(frozen=True)
class Field:
    """One key of a config group and what it allows.

    ``kind``: ``int`` (``low`` the minimum, ``high`` the maximum or inf), ``real`` (range
    ``[low, high]``, ends open with ``low_open`` / ``high_open``; always finite), ``bool``,
    ``choice`` (one of ``choices``), ``str`` (non-empty) or ``int_list`` (a list of integers in
    ``[low, high]``, at least ``min_len`` long). ``optional``: null is allowed (``None`` is
    also what Hydra gives a key set to ``null``); ``if_present``: the key may be missing from
    the group. ``allowed`` replaces the generated "what is allowed" text.

    Example:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"optim": {"lr": [0.1]}})
        >>> try:
        ...     Real("lr", 0.0, low_open=True).check(cfg, "optim")
        ... except ConfigError as error:
        ...     print(error)
        optim.lr = [0.1]: must be a finite number > 0.0
    """

    key: str
    kind: str
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    choices: tuple = ()
    optional: bool = False
    if_present: bool = False
    min_len: int = 0
    allowed: str | None = None

    def path(self, group: str) -> str:
        return f"{group}.{self.key}" if group else self.key

    def check(self, cfg, group: str = "") -> None:
        path = self.path(group)
        if self.if_present:
            parent = _get(cfg, group) if group else cfg
            if not isinstance(parent, DictConfig) or self.key not in parent:
                return
        if self.allowed is None:
            self._check(cfg, path)
            return
        try:
            self._check(cfg, path)
        except ConfigError:
            pass
        else:
            return
        _fail(path, _get(cfg, path), self.allowed)  # outside the except: no chained traceback

    def _check(self, cfg, path):
        kind = self.kind
        if kind == "int":
            check_int(cfg, path, int(self.low), None if self.high == math.inf else int(self.high), optional=self.optional)
        elif kind == "real":
            check_range(cfg, path, self.low, self.high, low_open=self.low_open, high_open=self.high_open, optional=self.optional)
        elif kind == "bool":
            if not (self.optional and _get(cfg, path) is None):
                check_bool(cfg, path)
        elif kind == "choice":
            if not (self.optional and _get(cfg, path) is None):
                check_choice(cfg, path, self.choices)
        elif kind == "str":
            check_str(cfg, path, optional=self.optional)
        elif kind == "int_list":
            value = _get(cfg, path)
            if value is None and self.optional:
                return
            if (
                not isinstance(value, ListConfig)
                or len(value) < self.min_len
                or not all(_is_int(item) and self.low <= item <= self.high for item in value)
            ):
                _fail(path, value, f"must be a list of at least {self.min_len} integers in [{self.low}, {self.high}]")
        else:
            raise ValueError(f"Field kind {kind!r}: one of int, real, bool, choice, str, int_list")


def Int(key, minimum=0, maximum=None, **options) -> Field:
    """An integer field >= ``minimum`` (and <= ``maximum``)."""
    return Field(key, "int", minimum, math.inf if maximum is None else maximum, **options)


def Real(key, low=-math.inf, high=math.inf, **options) -> Field:
    """A finite real field in ``[low, high]`` (``low_open`` / ``high_open`` for open ends)."""
    return Field(key, "real", low, high, **options)


def Bool(key, **options) -> Field:
    return Field(key, "bool", **options)


def Choice(key, choices, **options) -> Field:
    return Field(key, "choice", choices=tuple(choices), **options)


def Str(key, **options) -> Field:
    return Field(key, "str", **options)


def IntList(key, low=-math.inf, high=math.inf, min_len=0, **options) -> Field:
    return Field(key, "int_list", low, high, min_len=min_len, **options)


Rule = Callable[[DictConfig], None]


@dataclass(frozen=True)
class Schema:
    """A config group's fields (checked in order) and then its cross-field rules.

    ``group``: the dotted path of the group (``""``: the top level). A rule is a function of the
    whole config that raises :class:`ConfigError` (use :func:`fail`).

    Example:
        >>> from omegaconf import OmegaConf
        >>> schema = Schema("eval", (Int("episodes", 1), Bool("video")))
        >>> try:
        ...     schema.check(OmegaConf.create({"eval": {"episodes": None, "video": False}}))
        ... except ConfigError as error:
        ...     print(error)
        eval.episodes = None: must be an integer >= 1
        >>> schema.keys()
        ('episodes', 'video')
    """

    group: str
    fields: tuple[Field, ...] = ()
    rules: tuple[Rule, ...] = ()
    #: keys only the rules check (no field of their own)
    also: tuple[str, ...] = ()
    #: refuse keys of the group that the schema does not declare (``+eval.episode=3``)
    strict: bool = False

    def check(self, cfg) -> None:
        if self.strict:
            refuse_unknown_keys(cfg, self.group, self.keys(), f"is not a key of {self.group}")
        for entry in self.fields:
            entry.check(cfg, self.group)
        for rule in self.rules:
            rule(cfg)

    def keys(self, cfg=None) -> tuple[str, ...]:
        """The keys this schema declares (``cfg`` is for :meth:`Options.keys`' signature)."""
        return tuple(entry.key for entry in self.fields) + self.also


@dataclass(frozen=True)
class Options:
    """A group whose keys depend on one of its own (``algo.name``, ``env.backend``, ...): the
    ``key``'s value picks the :class:`Schema` in ``options``. ``common`` is checked before it
    (and whatever the option), ``hint`` is added to the message of an unknown option,
    ``default`` is the option where the key is missing.

    Example:
        >>> from omegaconf import OmegaConf
        >>> head = Options("head", "name", {"categorical": Schema("head"), "gaussian": Schema("head", (Real("init_sigma", 0.0, low_open=True),))})
        >>> try:
        ...     head.check(OmegaConf.create({"head": {"name": "gaussian", "init_sigma": 0}}))
        ... except ConfigError as error:
        ...     print(error)
        head.init_sigma = 0: must be a finite number > 0.0
    """

    group: str
    key: str
    options: dict
    common: Schema | None = None
    hint: str = ""
    default: str | None = None
    #: refuse keys the option does not declare (added with ``+group.key=``, which Hydra's struct
    #: mode lets through): they would be ignored
    strict: bool = True

    def choice(self, cfg):
        node = _get(cfg, self.group)
        if self.default is not None and (not isinstance(node, DictConfig) or self.key not in node):
            return self.default
        path = f"{self.group}.{self.key}"
        value = _get(cfg, path)
        if isinstance(value, (DictConfig, ListConfig)) or isinstance(value, bool) or value not in self.options:
            _fail(path, value, f"must be one of {', '.join(self.options)}{self.hint}")
        return value

    def schema(self, cfg) -> Schema:
        return self.options[self.choice(cfg)]

    def check_keys(self, cfg) -> None:
        """Every key of the group is one the chosen option declares (a close match suggested).

        Example:
            >>> from omegaconf import OmegaConf
            >>> optim = Options("optim", "name", {"sgd": Schema("optim", (Real("lr", 0.0, low_open=True),))})
            >>> try:
            ...     optim.check_keys(OmegaConf.create({"optim": {"name": "sgd", "lr": 0.1, "lrr": 0.2}}))
            ... except ConfigError as error:
            ...     print(error)
            optim.lrr = 0.2: is not a key of optim with optim.name=sgd (it would be ignored); did you mean optim.lr?
        """
        refuse_unknown_keys(
            cfg, self.group, self.keys(cfg), f"is not a key of {self.group} with {self.group}.{self.key}={self.choice(cfg)}"
        )

    def keys(self, cfg) -> tuple[str, ...]:
        """The keys ``cfg``'s option declares: the name key, ``common``'s and the option's."""
        common = () if self.common is None else self.common.keys()
        return (self.key, *common, *self.schema(cfg).keys())

    def check(self, cfg) -> None:
        name = self.choice(cfg)
        if self.strict:
            self.check_keys(cfg)
        if self.common is not None:
            self.common.check(cfg)
        self.options[name].check(cfg)


def refuse_unknown_keys(cfg, group: str, declared, what: str) -> None:
    """Refuse a key of ``group`` (``""``: the top level) outside ``declared`` (it would be
    ignored), naming a close match or the declared keys."""
    import difflib

    node = _get(cfg, group) if group else cfg
    if not isinstance(node, DictConfig):
        return
    for key in node:
        name = str(key)
        if name not in declared:
            close = difflib.get_close_matches(name, declared, n=1)
            prefix = f"{group}." if group else ""
            hint = f"; did you mean {prefix}{close[0]}?" if close else f"; its keys: {', '.join(declared)}"
            _fail(f"{prefix}{name}", node[key], f"{what} (it would be ignored){hint}")


def fail(field, value, allowed):
    """Raise the one-line :class:`ConfigError` ``field = value: allowed`` (for schema rules)."""
    _fail(field, value, allowed)


# --- the walk ----------------------------------------------------------------------------------


def schemas() -> tuple:
    """The groups' schemas in the order :func:`validate` checks them: the top-level keys, the
    collector, evaluation, checkpoint and logger; the env (the algo's rules use
    ``env.num_envs``), the algo, network, head, optimizer, the budget against a batch; last the
    resume checkpoint (the only check that reads a file)."""
    from pg_modules.app.schemas.algo import ALGO
    from pg_modules.app.schemas.env import ENV
    from pg_modules.app.schemas.network import HEAD, NETWORK
    from pg_modules.app.schemas.run import BUDGET, CHECKPOINT, COLLECTOR, EVAL, LOGGER, OPTIM, RESUME, RUN

    return (RUN, COLLECTOR, EVAL, CHECKPOINT, LOGGER, ENV, ALGO, NETWORK, HEAD, OPTIM, BUDGET, RESUME)


def validate(cfg: DictConfig) -> None:
    """Raise :class:`ConfigError` on the first invalid field of a run config.

    Example:
        >>> from tests.helpers import compose_cfg
        >>> validate(compose_cfg("algo=ppo"))
        >>> try:
        ...     validate(compose_cfg("seed=-1"))
        ... except ConfigError as error:
        ...     print(error)
        seed = -1: must be an integer in [0, 4294967295]
    """
    for schema in schemas():
        schema.check(cfg)


def check_video(cfg):
    """``eval.video`` is a bool, ``eval.video_episodes`` an integer >= 1, and with videos on,
    imageio's ffmpeg plugin imports (a one-line ``pip install`` hint otherwise) and a gym env
    renders a frame (``pygame`` for classic control, an OpenGL backend for MuJoCo).

    Example:
        >>> from omegaconf import OmegaConf
        >>> try:
        ...     check_video(OmegaConf.create({"eval": {"video": "yes", "video_episodes": 1}}))
        ... except ConfigError as error:
        ...     print(error)
        eval.video = 'yes': must be true or false
    """
    from pg_modules.app.schemas.run import VIDEO

    VIDEO.check(cfg)


def check_logger(cfg):
    """The ``logger`` fields, and that the chosen backend's package imports (a one-line
    ``pip install`` hint otherwise). Configs without ``logger.name`` (before the logger group)
    log to CSV.

    Example:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"logger": {"name": "tb", "progress_bar": True, "interval_frames": 0}})
        >>> try:
        ...     check_logger(cfg)
        ... except ConfigError as error:
        ...     print(error)
        logger.name = 'tb': must be one of csv, tensorboard, wandb
    """
    from pg_modules.app.schemas.run import LOGGER

    LOGGER.check(cfg)


def _validate_model(cfg):
    """The ``network`` and ``head`` groups (their schemas in :mod:`pg_modules.app.schemas.network`)."""
    from pg_modules.app.schemas.network import HEAD, NETWORK

    NETWORK.check(cfg)
    HEAD.check(cfg)


def hydra_error_line(error: BaseException) -> str:
    """One line from a Hydra composition or override error (Hydra's own messages span lines:
    the choices of an unknown option, ``full_key``/``object_type`` of an unknown key).

    Example:
        >>> from tests.helpers import compose_cfg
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


#: the config groups every run has one option of (``~tuned`` is allowed: no recipe)
REQUIRED_GROUPS = ("network", "head", "optim", "collector", "logger", "algo", "env")
#: the run's folders Hydra creates before the run starts
HYDRA_FOLDER_KEYS = ("hydra.run.dir", "hydra.sweep.dir")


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
    import yaml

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
    """The one line (``config error: ...``) of a command line Hydra would refuse (an unknown
    key or option, a malformed override, a group removed with ``~``, an unknown ``tuned``
    recipe, a run or sweep folder that cannot be written) or :func:`validate` refuses, else
    ``None``; for a script's ``__main__`` to print and exit 2 before ``hydra.main`` prints
    Hydra's multi-line message or creates a folder. With ``-m``, every value of each swept key
    is composed and validated (the other keys at their first value). Other flags (``--cfg``,
    ``--help``, ...) are left to Hydra (``None``).

    Example:
        >>> from tests.helpers import CONF
        >>> print(override_error(["algo.gama=0.9"], CONF))
        config error: algo.gama = 0.9: is not a key of this config (Key 'gama' is not in struct)
        >>> print(override_error(["algo=ppo", "seed=[1"], CONF))
        config error: seed=[1: not a Hydra override (no viable alternative at input '[1')
        >>> print(override_error(["-m", "algo=ppo,sac"], CONF))
        config error: algo=sac: no such option; algo is one of a2c, ddpg, online_ac, ppo, qac, reinforce
        >>> override_error(["algo=ppo", "seed=3"], CONF) is None
        True
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.override_parser.types import ChoiceSweep
    from hydra.errors import HydraException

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

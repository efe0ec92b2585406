"""The schema language of the config groups: fields, schemas, and options picked by a name key.

This module is a leaf: it imports omegaconf and the standard library only, so that every
schema (next to the code it configures) can import it, and :mod:`pg_modules.app.config.validation`
can import the schemas. Every failure is a :class:`ConfigError` of one line ``field = value: what is allowed``.

Example:
    >>> from omegaconf import OmegaConf
    >>> try:
    ...     check_range(OmegaConf.create({"algo": {"gamma": 1.5}}), "algo.gamma", 0.0, 1.0)
    ... except ConfigError as error:
    ...     print(error)
    algo.gamma = 1.5: must be a number in [0.0, 1.0]
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from numbers import Real as _RealNumber

from omegaconf import DictConfig, ListConfig, OmegaConf

__all__ = [
    "ConfigError",
    "get",
    "fail",
    "check_range",
    "check_int",
    "check_choice",
    "check_bool",
    "check_str",
    "Field",
    "Int",
    "Real",
    "Bool",
    "Choice",
    "Str",
    "IntList",
    "RealList",
    "Rule",
    "Schema",
    "Options",
    "per_option",
    "refuse_unknown_keys",
]


class ConfigError(ValueError):
    """A config value that is out of range, of the wrong type, or impossible with another."""


def get(cfg, field: str):
    """The value at the dotted path ``field`` of ``cfg`` (``None`` where a parent is missing).

    Args:
        cfg: a ``DictConfig``.
        field: a dotted path such as ``"algo.gamma"``.

    Returns:
        The value (a missing ``???`` value raises omegaconf's ``MissingMandatoryValue``).

    Example:
        >>> get(OmegaConf.create({"algo": {"gamma": 0.99}}), "algo.gamma")
        0.99
    """
    return OmegaConf.select(cfg, field, throw_on_missing=True)


def fail(field: str, value, allowed: str):
    """Raise the one-line :class:`ConfigError` ``field = value: allowed`` (for schema rules).

    Args:
        field: the dotted path named in the message.
        value: the offending value (a ``DictConfig``/``ListConfig`` is shown as its plain container).
        allowed: what the field allows.

    Example:
        >>> try:
        ...     fail("seed", -1, "must be an integer >= 0")
        ... except ConfigError as error:
        ...     print(error)
        seed = -1: must be an integer >= 0
    """
    if isinstance(value, (DictConfig, ListConfig)):
        value = OmegaConf.to_container(value)
    raise ConfigError(f"{field} = {value!r}: {allowed}")


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_real(value) -> bool:
    return isinstance(value, _RealNumber) and not isinstance(value, bool)


def check_range(cfg, field, low=-math.inf, high=math.inf, *, low_open=False, high_open=False, optional=False):
    """Check that ``field`` is a finite real number within ``[low, high]`` (ends open when asked).

    Args:
        cfg: the config.
        field: the dotted path.
        low, high: the bounds (``inf``: none).
        low_open, high_open: exclude the bound.
        optional: null is allowed.

    Example:
        >>> try:
        ...     check_range(OmegaConf.create({"lr": 0}), "lr", 0.0, low_open=True)
        ... except ConfigError as error:
        ...     print(error)
        lr = 0: must be a finite number > 0.0
    """
    value = get(cfg, field)
    if value is None and optional:
        return
    if high == math.inf:  # no upper bound: infinity is never a usable value
        allowed = "must be a finite number" + ("" if low == -math.inf else f" {'>' if low_open else '>='} {low}")
    else:
        lo, hi = ("(" if low_open else "["), (")" if high_open else "]")
        allowed = f"must be a number in {lo}{low}, {high}{hi}"
    allowed += " or null" if optional else ""
    if not _is_real(value) or not math.isfinite(value):
        fail(field, value, allowed)
    if value < low or value > high or (low_open and value == low) or (high_open and value == high):
        fail(field, value, allowed)


def check_int(cfg, field, minimum=0, maximum=None, *, optional=False):
    """Check that ``field`` is an integer >= ``minimum`` (and <= ``maximum``; null too where ``optional``).

    Example:
        >>> try:
        ...     check_int(OmegaConf.create({"seed": 2**32}), "seed", 0, 2**32 - 1)
        ... except ConfigError as error:
        ...     print(error)
        seed = 4294967296: must be an integer in [0, 4294967295]
    """
    value = get(cfg, field)
    if value is None and optional:
        return
    allowed = f"must be an integer >= {minimum}" if maximum is None else f"must be an integer in [{minimum}, {maximum}]"
    if not _is_int(value) or value < minimum or (maximum is not None and value > maximum):
        fail(field, value, allowed + (" or null" if optional else ""))


def check_choice(cfg, field, choices):
    """Check that ``field`` is one of ``choices``.

    Example:
        >>> try:
        ...     check_choice(OmegaConf.create({"device": "tpu"}), "device", ("cpu", "cuda"))
        ... except ConfigError as error:
        ...     print(error)
        device = 'tpu': must be one of cpu, cuda
    """
    value = get(cfg, field)
    if isinstance(value, (DictConfig, ListConfig)) or isinstance(value, bool) or value not in choices:
        fail(field, value, f"must be one of {', '.join(map(str, choices))}")


def check_bool(cfg, field):
    """Check that ``field`` is ``true`` or ``false``."""
    value = get(cfg, field)
    if not isinstance(value, bool):
        fail(field, value, "must be true or false")


def check_str(cfg, field, *, optional=False, allowed="must be a string"):
    """Check that ``field`` is a non-empty string (or null where ``optional``)."""
    value = get(cfg, field)
    if value is None and optional:
        return
    if not isinstance(value, str) or not value:
        fail(field, value, allowed + (" or null" if optional and "null" not in allowed else ""))


@dataclass(frozen=True)
class Field:
    """One key of a config group and what it allows.

    Args:
        key: the key in its group.
        kind: ``int`` (``low`` the minimum, ``high`` the maximum or inf), ``real`` (range
            ``[low, high]``, ends open with ``low_open`` / ``high_open``; always finite), ``bool``,
            ``choice`` (one of ``choices``), ``str`` (non-empty), ``int_list`` or ``real_list`` (a
            list of integers, or of numbers, in ``[low, high]``, at least ``min_len`` long).
        optional: null is allowed (``None`` is also what Hydra gives a key set to ``null``).
        if_present: the key may be missing from the group.
        allowed: replaces the generated "what is allowed" text.

    Example:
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
        """The field's dotted path in ``group`` (``""``: the top level)."""
        return f"{group}.{self.key}" if group else self.key

    def check(self, cfg, group: str = "") -> None:
        """Raise :class:`ConfigError` if the field's value in ``cfg`` is not allowed."""
        path = self.path(group)
        if self.if_present:
            parent = get(cfg, group) if group else cfg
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
        fail(path, get(cfg, path), self.allowed)  # outside the except: no chained traceback

    def _check(self, cfg, path):
        kind = self.kind
        if kind == "int":
            check_int(cfg, path, int(self.low), None if self.high == math.inf else int(self.high), optional=self.optional)
        elif kind == "real":
            check_range(cfg, path, self.low, self.high, low_open=self.low_open, high_open=self.high_open, optional=self.optional)
        elif kind == "bool":
            if not (self.optional and get(cfg, path) is None):
                check_bool(cfg, path)
        elif kind == "choice":
            if not (self.optional and get(cfg, path) is None):
                check_choice(cfg, path, self.choices)
        elif kind == "str":
            check_str(cfg, path, optional=self.optional)
        elif kind in ("int_list", "real_list"):
            value = get(cfg, path)
            if value is None and self.optional:
                return
            item_ok = _is_int if kind == "int_list" else _is_real
            if (
                not isinstance(value, ListConfig)
                or len(value) < self.min_len
                or not all(item_ok(item) and self.low <= item <= self.high for item in value)
            ):
                items = "integers" if kind == "int_list" else "numbers"
                fail(path, value, f"must be a list of at least {self.min_len} {items} in [{self.low}, {self.high}]")
        else:
            raise ValueError(f"Field kind {kind!r}: one of int, real, bool, choice, str, int_list, real_list")


def Int(key, minimum=0, maximum=None, **options) -> Field:
    """An integer field >= ``minimum`` (and <= ``maximum``)."""
    return Field(key, "int", minimum, math.inf if maximum is None else maximum, **options)


def Real(key, low=-math.inf, high=math.inf, **options) -> Field:
    """A finite real field in ``[low, high]`` (``low_open`` / ``high_open`` for open ends)."""
    return Field(key, "real", low, high, **options)


def Bool(key, **options) -> Field:
    """A ``true``/``false`` field."""
    return Field(key, "bool", **options)


def Choice(key, choices, **options) -> Field:
    """A field that is one of ``choices``."""
    return Field(key, "choice", choices=tuple(choices), **options)


def Str(key, **options) -> Field:
    """A non-empty string field."""
    return Field(key, "str", **options)


def IntList(key, low=-math.inf, high=math.inf, min_len=0, **options) -> Field:
    """A list of at least ``min_len`` integers in ``[low, high]``."""
    return Field(key, "int_list", low, high, min_len=min_len, **options)


def RealList(key, low=-math.inf, high=math.inf, min_len=0, **options) -> Field:
    """A list of at least ``min_len`` numbers in ``[low, high]``.

    Example:
        >>> try:
        ...     RealList("lambdas", 0.0, 1.0).check(OmegaConf.create({"d": {"lambdas": [0.9, 1.5]}}), "d")
        ... except ConfigError as error:
        ...     print(error)
        d.lambdas = [0.9, 1.5]: must be a list of at least 0 numbers in [0.0, 1.0]
    """
    return Field(key, "real_list", low, high, min_len=min_len, **options)


#: a cross-field rule: a function of the whole config that raises :class:`ConfigError` (use :func:`fail`)
Rule = Callable[[DictConfig], None]


@dataclass(frozen=True)
class Schema:
    """A config group's fields (checked in order) and then its cross-field rules.

    Args:
        group: the dotted path of the group (``""``: the top level).
        fields: the group's :class:`Field` entries.
        rules: functions of the whole config that raise :class:`ConfigError` (see :func:`fail`).
        also: keys only the rules check (no field of their own).
        strict: refuse keys of the group that the schema does not declare (``+eval.episode=3``).

    Example:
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
    also: tuple[str, ...] = ()
    strict: bool = False

    def check(self, cfg) -> None:
        """Raise :class:`ConfigError` on the first field or rule ``cfg`` breaks."""
        if self.strict:
            refuse_unknown_keys(cfg, self.group, self.keys(), f"is not a key of {self.group}")
        for entry in self.fields:
            entry.check(cfg, self.group)
        for rule in self.rules:
            rule(cfg)

    def keys(self, cfg=None) -> tuple[str, ...]:
        """The keys this schema declares (``cfg`` is for :meth:`Options.keys`' signature)."""
        return tuple(entry.key for entry in self.fields) + self.also


def per_option(group: str, names: Iterable[str], schemas: dict[str, Schema] | None = None) -> dict[str, Schema]:
    """The ``options`` of an :class:`Options`, one per name of the code's own list of choices.

    Args:
        group: the group's dotted path (the schema of a name without one: ``Schema(group)``).
        names: the choices, declared once next to the code they configure (e.g. ``HEADS``), in order.
        schemas: the schemas of the names that have keys of their own.

    Returns:
        ``{name: schema}`` in the order of ``names``; a schema of a name outside ``names`` raises ``ValueError``.

    Example:
        >>> list(per_option("head", ("categorical", "gaussian"), {"gaussian": Schema("head", (Bool("clip"),))}))
        ['categorical', 'gaussian']
    """
    names = tuple(names)
    schemas = schemas or {}
    unknown = [name for name in schemas if name not in names]
    if unknown:
        raise ValueError(f"{group}: schemas of unknown options {unknown}; the options are {', '.join(names)}")
    return {name: schemas.get(name, Schema(group)) for name in names}


@dataclass(frozen=True)
class Options:
    """A group whose keys depend on one of its own (``algo.name``, ``env.backend``, ...).

    Args:
        group: the group's dotted path.
        key: the key whose value picks the :class:`Schema` in ``options``.
        options: ``{value: schema}`` (see :func:`per_option`).
        common: checked before the option's schema, whatever the option.
        hint: added to the message of an unknown option.
        default: the option where the key is missing.
        strict: refuse keys the option does not declare (added with ``+group.key=``, which Hydra's
            struct mode lets through): they would be ignored.

    Example:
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
    strict: bool = True

    def choice(self, cfg):
        """The option ``cfg`` chooses (:class:`ConfigError` for an unknown one)."""
        node = get(cfg, self.group)
        if self.default is not None and (not isinstance(node, DictConfig) or self.key not in node):
            return self.default
        path = f"{self.group}.{self.key}"
        value = get(cfg, path)
        if isinstance(value, (DictConfig, ListConfig)) or isinstance(value, bool) or value not in self.options:
            fail(path, value, f"must be one of {', '.join(self.options)}{self.hint}")
        return value

    def schema(self, cfg) -> Schema:
        """The :class:`Schema` of the option ``cfg`` chooses."""
        return self.options[self.choice(cfg)]

    def check_keys(self, cfg) -> None:
        """Check that every key of the group is one the chosen option declares (a close match suggested).

        Example:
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
        """Raise :class:`ConfigError` on the first key, field or rule of the group ``cfg`` breaks."""
        name = self.choice(cfg)
        if self.strict:
            self.check_keys(cfg)
        if self.common is not None:
            self.common.check(cfg)
        self.options[name].check(cfg)


def refuse_unknown_keys(cfg, group: str, declared, what: str) -> None:
    """Refuse a key of ``group`` (``""``: the top level) outside ``declared`` (it would be ignored).

    Args:
        cfg: the config.
        group: the group's dotted path.
        declared: the keys the group may have.
        what: the message's reason; a close match, or else the declared keys, is added.

    Example:
        >>> try:
        ...     refuse_unknown_keys(OmegaConf.create({"eval": {"episode": 3}}), "eval", ("episodes",), "is not a key of eval")
        ... except ConfigError as error:
        ...     print(error)
        eval.episode = 3: is not a key of eval (it would be ignored); did you mean eval.episodes?
    """
    node = get(cfg, group) if group else cfg
    if not isinstance(node, DictConfig):
        return
    for key in node:
        name = str(key)
        if name not in declared:
            close = difflib.get_close_matches(name, declared, n=1)
            prefix = f"{group}." if group else ""
            hint = f"; did you mean {prefix}{close[0]}?" if close else f"; its keys: {', '.join(declared)}"
            fail(f"{prefix}{name}", node[key], f"{what} (it would be ignored){hint}")

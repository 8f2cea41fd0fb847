"""Settings: the one place where a stage's parameters live.

Every stage has one frozen dataclass of settings (:class:`histact.stages.ik.IKSettings`, ...)
deriving from :class:`Settings`. Its fields are declared with :func:`setting`, which records the
parameter's help text, unit, allowed values and bounds beside its one default. From that single
declaration come

* the checks (on construction: values coerced to the annotated type, choices, bounds), so a bad
  value fails with one line naming the parameter, wherever it came from;
* the command-line options (:func:`add_arguments`, :func:`from_arguments`), whose help shows
  every default and unit;
* the study config's TOML table (:meth:`Settings.from_mapping`, unknown keys refused);
* the record written with every result (:meth:`Settings.to_dict`) and the parameter tables of
  the documentation (:meth:`Settings.describe`).

Types understood in the annotations: ``bool``, ``int``, ``float``, ``str``, ``X | None`` of
those, ``tuple[X, ...]`` and fixed-length ``tuple[X, X]``, ``dict[str, X]`` (TOML tables, config
only) and ``Any`` (config only). ``None`` is spelled ``none`` in TOML and on the command line.

This module imports nothing heavy: the command line builds its parsers from it without loading
NumPy's friends.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any, ClassVar

from histact.errors import HistactError

_SPEC_KEY = "histact.setting"
NONE_WORD = "none"


@dataclass(frozen=True)
class Spec:
    """What :func:`setting` records of a parameter besides its default."""

    help: str
    unit: str = ""
    choices: tuple[Any, ...] = ()
    minimum: float | None = None  # inclusive
    maximum: float | None = None  # inclusive
    above: float | None = None  # exclusive lower bound
    option: str | None = None  # command-line name (default --field-name); "" = config only
    metavar: str | tuple[str, ...] | None = None
    none: str = ""  # what None means, for the help text ("no filter")


def setting(
    default: Any,
    help: str,
    *,
    unit: str = "",
    choices: tuple[Any, ...] = (),
    minimum: float | None = None,
    maximum: float | None = None,
    above: float | None = None,
    option: str | None = None,
    metavar: str | tuple[str, ...] | None = None,
    none: str = "",
) -> Any:
    """A settings field: its one default and what the checks, the CLI and the docs need.

    Mutable defaults (dicts, lists) are copied for every instance.
    """
    spec = Spec(help, unit, tuple(choices), minimum, maximum, above, option, metavar, none)
    metadata = {_SPEC_KEY: spec}
    if isinstance(default, dict):
        frozen = dict(default)
        return dataclasses.field(default_factory=lambda: dict(frozen), metadata=metadata)
    if isinstance(default, list):
        default = tuple(default)
    return dataclasses.field(default=default, metadata=metadata)


def spec_of(field: dataclasses.Field) -> Spec:
    """The :class:`Spec` of a settings field (an empty one for plain dataclass fields)."""
    return field.metadata.get(_SPEC_KEY) or Spec(help="")


@dataclass(frozen=True)
class Kind:
    """A field's type, decoded from its annotation."""

    base: Any  # bool, int, float, str, tuple, dict or object (anything)
    optional: bool = False
    items: Any = None  # element type of a tuple, value type of a dict
    length: int | None = None  # fixed tuple length


@cache
def kinds(cls: type) -> dict[str, Kind]:
    """{field name: :class:`Kind`} of a settings class."""
    hints = typing.get_type_hints(cls)
    return {f.name: _decode(hints[f.name], cls, f.name) for f in dataclasses.fields(cls)}


def _decode(annotation, cls, name) -> Kind:
    optional = False
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        members = typing.get_args(annotation)
        args = [a for a in members if a is not type(None)]
        optional = len(args) < len(members)
        if len(args) != 1:
            raise TypeError(f"{cls.__name__}.{name}: only X | None unions can be settings")
        annotation = args[0]
        origin = typing.get_origin(annotation)
    if annotation in (bool, int, float, str):
        return Kind(annotation, optional)
    if annotation is Any:
        return Kind(object, optional)
    if origin is tuple:
        args = typing.get_args(annotation)
        if len(args) == 2 and args[1] is Ellipsis:
            return Kind(tuple, optional, args[0])
        if args and all(a is args[0] for a in args):
            return Kind(tuple, optional, args[0], len(args))
    if origin is dict and typing.get_args(annotation)[0] is str:
        return Kind(dict, optional, typing.get_args(annotation)[1])
    raise TypeError(f"{cls.__name__}.{name}: {annotation!r} is not a settings type")


class SettingError(HistactError):
    """A setting given a value it cannot take; ``source`` is the setting's key."""


class Settings:
    """Base of every stage's settings; subclasses are ``@dataclass(frozen=True)``.

    ``section`` names the study config's TOML table that holds these settings (``[ik]``).
    Construction coerces and checks every field (:class:`SettingError` naming the key);
    :meth:`check` adds checks across fields.
    """

    section: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = _coerce(type(self), field, getattr(self, field.name), self.key(field.name))
            object.__setattr__(self, field.name, value)
        self.check()

    def check(self) -> None:
        """Checks across fields; override and raise :class:`SettingError`."""

    @classmethod
    def key(cls, name: str) -> str:
        """The config key of field ``name``: ``section.name``."""
        return f"{cls.section}.{name}" if cls.section else name

    @classmethod
    def from_mapping(
        cls, table: Mapping[str, Any], source=None, base: Settings | None = None
    ) -> Settings:
        """Settings from a TOML table; keys absent keep ``base``'s values (default: the
        defaults). Unknown keys and bad values are :class:`HistactError` naming ``source``
        (the config file) and the key."""
        where = f"[{cls.section}]" if cls.section else "the settings"
        if not isinstance(table, Mapping):
            raise HistactError(source, f"{where} must be a table")
        known = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(table) - set(known))
        if unknown:
            raise HistactError(
                source,
                f"unknown key(s) in {where}: {', '.join(unknown)} "
                f"(known: {', '.join(sorted(known))})",
            )
        values = {}
        fields = {f.name: f for f in dataclasses.fields(cls)}
        for key, value in table.items():
            choices = spec_of(fields[key]).choices
            if kinds(cls)[key].optional and value == NONE_WORD and NONE_WORD not in choices:
                value = None
            values[key] = value
        try:
            if base is not None:
                return dataclasses.replace(base, **values)
            return cls(**values)
        except SettingError as error:
            raise HistactError(source, f"{error.source} {error.message}") from None

    def to_dict(self) -> dict[str, Any]:
        """Every parameter as plain JSON values (tuples as lists)."""
        return {f.name: plain(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def replace(self, **changes) -> Settings:
        """A copy with some fields changed (checked as on construction)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def describe(cls) -> list[dict[str, Any]]:
        """One row per parameter: name, option, type, unit, default, help."""
        defaults = cls()
        rows = []
        for field in dataclasses.fields(cls):
            spec = spec_of(field)
            rows.append(
                {
                    "name": field.name,
                    "option": option_name(field),
                    "type": _type_text(kinds(cls)[field.name]),
                    "unit": spec.unit,
                    "default": plain(getattr(defaults, field.name)),
                    "help": spec.help,
                }
            )
        return rows


def _coerce(cls, field: dataclasses.Field, value, key: str):
    kind = kinds(cls)[field.name]
    spec = spec_of(field)
    if value is None:
        if kind.optional:
            return None
        raise SettingError(key, "must be given (it cannot be none)")
    if kind.base is object:
        return value
    if kind.base is bool:
        if not isinstance(value, bool):
            raise SettingError(key, f"must be true or false, not {value!r}")
    elif kind.base in (int, float):
        value = _number(value, kind.base, key)
    elif kind.base is str:
        if not isinstance(value, str):
            raise SettingError(key, f"must be a string, not {value!r}")
    elif kind.base is tuple:
        if isinstance(value, str) or not isinstance(value, list | tuple):
            raise SettingError(key, f"must be a list, not {value!r}")
        value = tuple(_element(kind.items, v, key) for v in value)
        if kind.length is not None and len(value) != kind.length:
            raise SettingError(key, f"must hold {kind.length} values, not {len(value)}")
    elif kind.base is dict:
        if not isinstance(value, Mapping):
            raise SettingError(key, f"must be a table, not {value!r}")
        value = {str(k): _element(kind.items, v, f"{key}.{k}") for k, v in value.items()}
    members = value if kind.base is tuple else (value,)
    if spec.choices:
        for member in members:
            if member not in spec.choices:
                shown = ", ".join(map(str, spec.choices))
                raise SettingError(key, f"must be one of {shown}, not {member!r}")
    for member in members:
        if isinstance(member, int | float) and not isinstance(member, bool):
            _check_bounds(spec, member, key)
    return value


def _element(kind, value, key):
    if kind in (int, float):
        return _number(value, kind, key)
    if kind is str and not isinstance(value, str):
        raise SettingError(key, f"must hold strings, not {value!r}")
    if kind is bool and not isinstance(value, bool):
        raise SettingError(key, f"must hold true or false, not {value!r}")
    if typing.get_origin(kind) is tuple:
        if isinstance(value, str) or not isinstance(value, list | tuple):
            raise SettingError(key, f"must be a list, not {value!r}")
        inner = typing.get_args(kind)[0]
        return tuple(_element(inner, v, key) for v in value)
    return value


def _number(value, kind, key):
    if isinstance(value, bool) or not isinstance(value, int | float):
        word = "an integer" if kind is int else "a number"
        raise SettingError(key, f"must be {word}, not {value!r}")
    if kind is int:
        if isinstance(value, float) and not value.is_integer():
            raise SettingError(key, f"must be an integer, not {value!r}")
        return int(value)
    return float(value)


def _check_bounds(spec: Spec, number, key) -> None:
    if number != number:  # NaN
        raise SettingError(key, "must be a number, not NaN")
    if spec.minimum is not None and number < spec.minimum:
        raise SettingError(key, f"must be at least {spec.minimum:g}, not {number:g}")
    if spec.maximum is not None and number > spec.maximum:
        raise SettingError(key, f"must be at most {spec.maximum:g}, not {number:g}")
    if spec.above is not None and not number > spec.above:
        raise SettingError(key, f"must be greater than {spec.above:g}, not {number:g}")


def plain(value):
    """``value`` as plain JSON data (tuples and lists as lists, dicts with str keys)."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    return value


def _type_text(kind: Kind) -> str:
    names = {bool: "bool", int: "int", float: "float", str: "str", object: "any"}
    if kind.base is tuple:
        text = f"list of {names.get(kind.items, 'lists')}"
        if kind.length:
            text = f"{kind.length} {names.get(kind.items, 'value')}s"
    elif kind.base is dict:
        text = "table"
    else:
        text = names[kind.base]
    return f"{text} or none" if kind.optional else text


# =============================================================================================
# The command line
# =============================================================================================

_DEST = "setting:"


class _Given:
    """``none`` typed on the command line (distinct from an option left out)."""


GIVEN_NONE = _Given()


def option_name(field: dataclasses.Field) -> str | None:
    """``--field-name`` (or the spec's ``option``); None when the field is config-only."""
    spec = spec_of(field)
    if spec.option == "":
        return None
    return spec.option or "--" + field.name.replace("_", "-")


def offered(cls: type[Settings]) -> list[dataclasses.Field]:
    """The fields of ``cls`` that :func:`add_arguments` turns into options."""
    return [
        f
        for f in dataclasses.fields(cls)
        if option_name(f) is not None and kinds(cls)[f.name].base not in (dict, object)
    ]


def add_arguments(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type[Settings],
    *,
    skip: tuple[str, ...] = (),
    defaults: Settings | None = None,
) -> None:
    """One option per field of ``cls`` (but ``skip``), each help showing its default and unit
    (``defaults`` overrides what is shown, e.g. values from a setup file). Options left out
    parse as absent: :func:`from_arguments` keeps the base values for them."""
    defaults = defaults if defaults is not None else cls()
    for field in offered(cls):
        if field.name in skip:
            continue
        kind = kinds(cls)[field.name]
        spec = spec_of(field)
        shown = default_text(getattr(defaults, field.name), spec)
        text = f"{spec.help} (default: {shown})" if spec.help else f"default: {shown}"
        options: dict[str, Any] = {"dest": _DEST + field.name, "default": None}
        if kind.base is bool:
            parser.add_argument(
                option_name(field), action=argparse.BooleanOptionalAction, help=text, **options
            )
            continue
        if kind.base is tuple:
            options["nargs"] = kind.length or "+"
            options["type"] = _parser(kind.items, False)
        else:
            options["type"] = _parser(kind.base, kind.optional)
        if spec.choices:
            words = [str(c) for c in spec.choices] + ([NONE_WORD] if kind.optional else [])
            options["metavar"] = spec.metavar or "{" + ",".join(words) + "}"
            options["type"] = _chooser(options["type"], spec.choices, kind.optional)
        else:  # not argparse's default, the dest (setting:<name>) upper-cased
            options["metavar"] = spec.metavar or field.name.upper()
        if kind.optional and kind.base is tuple:
            options["type"] = _parser(kind.items, True)
        parser.add_argument(option_name(field), help=text, **options)


def _parser(base, optional: bool):
    def parse(text: str):
        if optional and text.lower() == NONE_WORD:
            return GIVEN_NONE
        if base is str:
            return text
        try:
            return base(text)
        except ValueError:
            word = "an integer" if base is int else "a number"
            alternative = f" or '{NONE_WORD}'" if optional else ""
            raise argparse.ArgumentTypeError(f"{text!r} is not {word}{alternative}") from None

    parse.__name__ = getattr(base, "__name__", "value")
    return parse


def _chooser(convert, choices, optional: bool):
    def choose(text: str):
        value = convert(text)
        if value is GIVEN_NONE or value in choices:
            return value
        words = ", ".join(map(str, choices)) + (f", {NONE_WORD}" if optional else "")
        raise argparse.ArgumentTypeError(f"{text!r} is not one of {words}")

    choose.__name__ = "choice"
    return choose


def default_text(value, spec: Spec) -> str:
    """How a help text shows a default."""
    if value is None:
        return NONE_WORD + (f" ({spec.none})" if spec.none else "")
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, tuple):
        return " ".join(_number_text(v) for v in value) if value else "none given"
    if isinstance(value, str):
        text = value if value else "''"
    else:
        text = _number_text(value)
    return f"{text} {spec.unit}" if spec.unit and spec.unit != "1" else text


def _number_text(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def from_arguments(
    args: argparse.Namespace, cls: type[Settings], base: Settings | None = None
) -> Settings:
    """``base`` (default: the defaults) with the options given on the command line; a bad
    value is a :class:`HistactError` naming the option."""
    changes = {}
    for field in offered(cls):
        given = getattr(args, _DEST + field.name, None)
        if given is None:
            continue
        if isinstance(given, list):
            given = tuple(None if v is GIVEN_NONE else v for v in given)
            if any(v is None for v in given):
                given = None
        changes[field.name] = None if given is GIVEN_NONE else given
    base = base if base is not None else cls()
    try:
        return dataclasses.replace(base, **changes)
    except SettingError as error:
        for field in offered(cls):
            if error.source == cls.key(field.name):
                raise HistactError(option_name(field), error.message) from None
        raise


def given(args: argparse.Namespace, name: str) -> bool:
    """Whether the option of settings field ``name`` was given on the command line."""
    return getattr(args, _DEST + name, None) is not None


__all__ = [
    "GIVEN_NONE",
    "SettingError",
    "Settings",
    "Spec",
    "add_arguments",
    "default_text",
    "from_arguments",
    "given",
    "kinds",
    "offered",
    "option_name",
    "plain",
    "setting",
    "spec_of",
]

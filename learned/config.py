"""Dataclass configs as command-line options and YAML files.

A config is a dataclass whose fields carry their help text (`option(default, "help")`). The
same class then gives:
- `add_options(parser, Config)`: one argparse option per field (nested dataclasses with their
  prefix), with its help and its default shown; options left off parse as None;
- `load_yaml(path)` and `check_mapping(Config, mapping)`: a YAML file's (partial) mapping,
  type-checked field by field, a ConfigError naming the file and the bad field otherwise;
- `given_options(args, Config)`: the options given on the command line, as a mapping;
- `merged(config, mapping)`: the config with a mapping's fields replaced.

Precedence is the caller's: defaults, then the file, then the command line.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from pathlib import Path

import yaml

from perception.errors import UserError


class ConfigError(UserError):
    """A config file or value that does not fit its dataclass; the message names where."""


def option(default=dataclasses.MISSING, help: str = "", *, factory=dataclasses.MISSING, flags: tuple[str, ...] = (),
           cli: bool = True):
    """A dataclass field with help text. `flags`: the option strings on the command line
    (default: --field-name under the prefix); `cli=False`: the field is set in files only."""
    metadata = {"help": help, "flags": tuple(flags), "cli": cli}
    if factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Keeps the description's line breaks and shows each option's default, unless its help
    states it already or it has none to show."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if "%(default)" in text or "(default" in text or default is None or default is argparse.SUPPRESS \
                or default is False or (isinstance(default, list) and not default):
            return text
        if not action.option_strings:
            return text
        return text + " (default: %(default)s)"


# ----------------------------------------------------------------------------------------------
# Types


def field_types(cls) -> dict[str, object]:
    return typing.get_type_hints(cls)


def _optional(kind) -> tuple[object, bool]:
    """(the type inside X | None, whether None is allowed)."""
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        arguments = [a for a in typing.get_args(kind) if a is not type(None)]
        if len(arguments) == 1:
            return arguments[0], len(arguments) < len(typing.get_args(kind))
    return kind, False


def _type_name(kind) -> str:
    inner, nullable = _optional(kind)
    if typing.get_origin(inner) in (tuple, list):
        name = f"list of {typing.get_args(inner)[0].__name__}"
    else:
        name = getattr(inner, "__name__", str(inner))
    return name + (" or null" if nullable else "")


def convert(kind, value, where: str):
    """`value` (as YAML or JSON gives it) as a value of the field type `kind`; ConfigError
    naming `where` when it is not one."""
    inner, nullable = _optional(kind)
    if value is None:
        if nullable:
            return None
        raise ConfigError(f"{where}: expected {_type_name(kind)}, got null")
    if dataclasses.is_dataclass(inner):
        return check_mapping(inner, value, where)
    origin = typing.get_origin(inner)
    if origin in (tuple, list):
        (element, *_) = typing.get_args(inner)
        if isinstance(value, str) or not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected {_type_name(kind)}, got {value!r}")
        items = [convert(element, v, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if inner is dict or origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        return dict(value)
    if inner is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if inner is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if inner is float:
        if isinstance(value, str):  # YAML 1.1 reads 1e-3 (no dot) as a string
            try:
                return float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if inner in (str, Path):
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value if inner is str else Path(value)
    return value


def check_mapping(cls, mapping, where: str = "") -> dict:
    """A (partial) mapping of `cls`'s fields, each value converted to its field's type (a
    nested dataclass's as a mapping of its own); ConfigError for an unknown field or a value
    of the wrong type."""
    if not isinstance(mapping, dict):
        raise ConfigError(f"{where or cls.__name__}: expected a mapping of {cls.__name__}'s fields, got {mapping!r}")
    kinds = field_types(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    checked = {}
    for key, value in mapping.items():
        path = f"{where}.{key}" if where else str(key)
        if key not in names:
            raise ConfigError(f"{path}: unknown field (known: {', '.join(names)})")
        checked[key] = convert(kinds[key], value, path)
    return checked


def merged(config, mapping: dict):
    """`config` with the fields of `mapping` (check_mapping's output) replaced; a nested
    dataclass is merged field by field."""
    changes = {}
    for key, value in mapping.items():
        current = getattr(config, key)
        if dataclasses.is_dataclass(current) and isinstance(value, dict):
            changes[key] = merged(current, value)
        elif isinstance(current, dict) and isinstance(value, dict):
            changes[key] = {**current, **value}
        else:
            changes[key] = value
    return dataclasses.replace(config, **changes)


def from_mapping(cls, mapping: dict, where: str = ""):
    """`cls()` with a mapping's fields (type-checked); for a file of the dataclass."""
    return merged(cls(), check_mapping(cls, mapping, where))


def as_mapping(config) -> dict:
    """A config as plain YAML/JSON values (tuples as lists, paths as strings)."""

    def plain(value):
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        if isinstance(value, Path):
            return str(value)
        return value

    return plain(dataclasses.asdict(config))


# ----------------------------------------------------------------------------------------------
# Files


def load_yaml(path: Path) -> dict:
    """The mapping a YAML config file holds (an empty file holds none); ConfigError naming the
    file when it cannot be read or is not a mapping."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as error:
        raise ConfigError(f"{path}: cannot read ({error.strerror or error})") from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(error, "problem", None) or "malformed YAML"
        raise ConfigError(f"{path}: not valid YAML{at} ({problem})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of config fields, got {type(data).__name__}")
    return data


def load_file(cls, path: Path) -> dict:
    """A YAML file's fields of `cls`, type-checked (check_mapping), for `merged`; ConfigError
    naming the file and the field."""
    try:
        return check_mapping(cls, load_yaml(path))
    except ConfigError as error:
        message = str(error)
        raise ConfigError(message if message.startswith(str(path)) else f"{path}: {message}") from None


def dump_yaml(mapping: dict) -> str:
    return yaml.safe_dump(mapping, sort_keys=False)


# ----------------------------------------------------------------------------------------------
# Command line


def _flag(prefix: str, name: str) -> str:
    return "--" + (prefix + name).replace("_", "-")


def _dest(prefix: str, name: str) -> str:
    return "config__" + (prefix + name).replace("-", "_")


def _shown(value) -> str:
    if isinstance(value, (list, tuple)):
        return ",".join(map(str, value)) if value else "none"
    if value is None:
        return "none"
    return str(value)


def _parse_list(element):
    def parse(text: str):
        items = [t for t in text.split(",") if t]
        return tuple(element(t) for t in items)

    return parse


# What an option of an optional field parses "none" to (a None would read as not given).
_NULL = type("_Null", (), {"__repr__": lambda self: "none"})()


def _parse_optional(element):
    def parse(text: str):
        return _NULL if text.lower() in ("none", "null") else element(text)

    return parse


def add_options(parser, cls, prefix: str = "", defaults=None, default_notes: dict[str, str] | None = None) -> None:
    """One option per field of `cls` (and of its nested dataclasses, as PREFIX-FIELD-...), on
    `parser` (or an argument group). Each shows its help and the default of `defaults` (an
    instance; `cls()` when None); `default_notes` replaces the shown default of the named
    fields (e.g. one that depends on the method). Options not given parse as None."""
    defaults = cls() if defaults is None else defaults
    notes = default_notes or {}
    kinds = field_types(cls)
    for field in dataclasses.fields(cls):
        if not field.metadata.get("cli", True):
            continue
        kind, nullable = _optional(kinds[field.name])
        value = getattr(defaults, field.name)
        if dataclasses.is_dataclass(kind):
            add_options(parser, kind, prefix=field.metadata.get("prefix", field.name + "-"), defaults=value,
                        default_notes={k[len(field.name) + 1:]: v for k, v in notes.items() if k.startswith(field.name + ".")})
            continue
        flags = field.metadata.get("flags") or (_flag(prefix, field.name),)
        shown = notes.get(field.name, _shown(value))
        text = f"{field.metadata.get('help', '')} (default: {shown})".strip()
        dest = _dest(prefix, field.name)
        if kind is bool:
            parser.add_argument(*flags, dest=dest, action=argparse.BooleanOptionalAction, default=None, help=text)
            continue
        origin = typing.get_origin(kind)
        if origin in (tuple, list):
            element = typing.get_args(kind)[0]
            parse, metavar = _parse_list(element), "A,B,..."
        else:
            parse = kind if kind in (int, float, str, Path) else str
            metavar = {int: "N", float: "X", Path: "PATH"}.get(kind, "TEXT")
        if nullable:
            parse = _parse_optional(parse)
        parser.add_argument(*flags, dest=dest, type=parse, default=None, metavar=metavar, help=text)


def given_options(args: argparse.Namespace, cls, prefix: str = "") -> dict:
    """The fields of `cls` given on the command line (add_options' options that are not None),
    as a mapping for `merged`."""
    given = {}
    kinds = field_types(cls)
    for field in dataclasses.fields(cls):
        kind, _ = _optional(kinds[field.name])
        if dataclasses.is_dataclass(kind):
            nested = given_options(args, kind, field.metadata.get("prefix", field.name + "-"))
            if nested:
                given[field.name] = nested
            continue
        value = getattr(args, _dest(prefix, field.name), None)
        if value is _NULL:
            given[field.name] = None
        elif value is not None:
            given[field.name] = list(value) if typing.get_origin(kind) is list else value
    return given

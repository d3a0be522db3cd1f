"""Typed YAML configuration: parse once at the edge into frozen, validated dataclasses.

Every problem (missing file, YAML syntax, unknown key, wrong type, value out of range,
missing key) raises :class:`ConfigError`, whose one-line message names the file and the
dotted key. The CLI turns it into that line on stderr and exit code 2.

Range limits are declared on the dataclass fields with :func:`bounded`; cross-field rules
go into ``__post_init__`` and raise ``ValueError``, which is reported against the
dataclass's key.

A dataclass whose settings are grouped in sections (fields that are dataclasses
themselves) may declare ``accepts_flat_section_keys: ClassVar[bool] = True``: a key of one
of its sections given directly under it (``fdi.k_sigma`` for ``fdi.bls.k_sigma``) is moved
into its section with one warning line naming both keys; given in both places it is an
error. Which section a key belongs to is read from the sections' fields
(:func:`section_of_keys`).
"""

import dataclasses
import enum
import functools
import logging
import math
import re
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")

log = logging.getLogger(__name__)


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e7`` and ``2.0e-13`` as floats (YAML 1.2 style)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


class ConfigError(Exception):
    """A configuration file or value is unusable. ``str()`` is one line: file, key, reason."""

    def __init__(self, source: str, key: str, message: str) -> None:
        super().__init__(source, key, message)
        self.source = source
        self.key = key
        self.message = message

    def __str__(self) -> str:
        where = f"{self.source}: {self.key}" if self.key else self.source
        return f"{where}: {self.message}"


def bounded(
    default: Any = dataclasses.MISSING,
    *,
    ge: float | None = None,
    le: float | None = None,
    gt: float | None = None,
    lt: float | None = None,
) -> Any:
    """A dataclass field with numeric limits checked by :func:`from_mapping`."""
    limits = {"ge": ge, "le": le, "gt": gt, "lt": lt}
    meta = {k: v for k, v in limits.items() if v is not None}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _check_limits(value: float, meta: Mapping[str, Any], source: str, path: str) -> None:
    if "ge" in meta and not value >= meta["ge"]:
        raise ConfigError(source, path, f"must be >= {meta['ge']}, got {value}")
    if "le" in meta and not value <= meta["le"]:
        raise ConfigError(source, path, f"must be <= {meta['le']}, got {value}")
    if "gt" in meta and not value > meta["gt"]:
        raise ConfigError(source, path, f"must be > {meta['gt']}, got {value}")
    if "lt" in meta and not value < meta["lt"]:
        raise ConfigError(source, path, f"must be < {meta['lt']}, got {value}")


def _convert(tp: Any, value: Any, source: str, path: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        return _convert_union(args, value, source, path)
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(source, path, f"must be one of {list(args)}, got {value!r}")
        return value
    if origin is tuple:
        return _convert_tuple(args, value, source, path)
    if origin in (dict, Mapping) or tp is dict:
        return _convert_mapping(args, value, source, path)
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return from_mapping(tp, value, source=source, path=path)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        names = [m.name for m in tp] if not issubclass(tp, str) else [m.value for m in tp]
        try:
            return tp[value] if not issubclass(tp, str) else tp(value)
        except (KeyError, ValueError, TypeError):
            raise ConfigError(source, path, f"must be one of {names}, got {value!r}") from None
    if tp in (bool, int, float, str):
        return _convert_scalar(tp, value, source, path)
    raise ConfigError(source, path, f"unsupported field type {_type_name(tp)}")


def _convert_union(args: tuple[Any, ...], value: Any, source: str, path: str) -> Any:
    if value is None and type(None) in args:
        return None
    errors = []
    for arg in args:
        if arg is type(None):
            continue
        try:
            return _convert(arg, value, source, path)
        except ConfigError as exc:
            errors.append(exc.message)
    raise ConfigError(source, path, "; ".join(errors))


def _convert_tuple(args: tuple[Any, ...], value: Any, source: str, path: str) -> tuple[Any, ...]:
    if not isinstance(value, list | tuple):
        raise ConfigError(source, path, f"must be a list, got {type(value).__name__}")
    if len(args) == 2 and args[1] is Ellipsis:
        return tuple(_convert(args[0], v, source, _join(path, i)) for i, v in enumerate(value))
    if len(value) != len(args):
        raise ConfigError(source, path, f"must have {len(args)} items, got {len(value)}")
    pairs = enumerate(zip(args, value, strict=True))
    return tuple(_convert(a, v, source, _join(path, i)) for i, (a, v) in pairs)


def _convert_mapping(args: tuple[Any, ...], value: Any, source: str, path: str) -> dict[Any, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(source, path, f"must be a mapping, got {type(value).__name__}")
    key_tp, val_tp = args if args else (str, Any)
    return {_convert(key_tp, k, source, _join(path, str(k))):
            _convert(val_tp, v, source, _join(path, str(k))) for k, v in value.items()}


def _convert_scalar(tp: type, value: Any, source: str, path: str) -> Any:
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, path, f"must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, path, f"must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, path, f"must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(source, path, f"must be finite, got {value!r}")
        return float(value)
    if not isinstance(value, str):
        raise ConfigError(source, path, f"must be a string, got {value!r}")
    return value


def from_mapping(cls: type[T], data: Any, *, source: str, path: str = "") -> T:
    """Build the frozen dataclass ``cls`` from parsed YAML ``data``.

    Raises:
        ConfigError: unknown or missing key, wrong type, value out of its limits, or a
            ``ValueError`` from the dataclass's own ``__post_init__``.
    """
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(source, path or "(top level)", f"must be a mapping, got {type(data).__name__}")
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    data = _move_section_keys(cls, data, source, path)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(str(k) for k in data if k not in fields)
    if unknown:
        allowed = ", ".join(sorted(fields))
        raise ConfigError(source, _join(path, unknown[0]), f"unknown key (allowed: {allowed})")
    kwargs: dict[str, Any] = {}
    for name, field in fields.items():
        key = _join(path, name)
        if name not in data:
            if field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
                raise ConfigError(source, key, "missing required key")
            continue
        value = _convert(hints[name], data[name], source, key)
        if field.metadata and isinstance(value, int | float) and not isinstance(value, bool):
            _check_limits(float(value), field.metadata, source, key)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise ConfigError(source, path or "(top level)", str(exc)) from None


def _sections(cls: type) -> dict[str, type]:
    """The fields of the dataclass ``cls`` that are dataclasses themselves: name -> type."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)
            if dataclasses.is_dataclass(hints[f.name]) and isinstance(hints[f.name], type)}


@functools.cache
def section_of_keys(cls: type) -> dict[str, str]:
    """For a dataclass that accepts flat section keys (module doc): every key of its
    sections -> the name of its section, read from the sections' fields (empty for any
    other dataclass). A key in two sections, or also one of ``cls``'s own, is a TypeError."""
    if not getattr(cls, "accepts_flat_section_keys", False):
        return {}
    own = {f.name for f in dataclasses.fields(cls)}
    table: dict[str, str] = {}
    for section, tp in _sections(cls).items():
        for f in dataclasses.fields(tp):
            if f.name in own or f.name in table:
                raise TypeError(f"{cls.__name__}: key {f.name} of section {section} is not "
                                "unique, a flat key could not be placed")
            table[f.name] = section
    return table


def _move_section_keys(cls: type, data: Mapping[Any, Any], source: str,
                       path: str) -> Mapping[Any, Any]:
    """``data`` with its flat section keys (module doc) moved into their sections."""
    table = section_of_keys(cls)
    flat = [k for k in data if k in table]
    if not flat:
        return data
    out = dict(data)
    for key in flat:
        section = table[key]
        old, new = _join(path, key), _join(_join(path, section), key)
        inner = out.get(section)
        if inner is None:
            inner = {}
        if not isinstance(inner, Mapping):
            raise ConfigError(source, _join(path, section),
                              f"must be a mapping, got {type(inner).__name__}")
        if key in inner:
            raise ConfigError(source, old, f"given twice, as {old} and as {new}: keep {new}")
        out[section] = {**inner, key: out.pop(key)}
        log.warning("%s: %s is now %s", source, old, new)
    return out


def move_section_keys(cls: type[Any], data: Any, *, source: str, path: str = "") -> Any:
    """``data`` (parsed YAML for ``cls``) with the flat section keys (module doc) moved into
    their sections at every level, warning once per key, as :func:`from_mapping` does; for
    mappings that are merged before they are loaded (one file's section key would otherwise
    meet another's flat one). Anything else in ``data`` is left for :func:`from_mapping`."""
    if not isinstance(data, Mapping):
        return data
    out = dict(_move_section_keys(cls, data, source, path))
    for name, tp in _sections(cls).items():
        if name in out:
            out[name] = move_section_keys(tp, out[name], source=source, path=_join(path, name))
    return out


def load_yaml(path: str | Path) -> Any:
    """Parse a YAML file. Raises ConfigError for a missing file or a syntax error."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(str(p), "", "file not found") from None
    except OSError as exc:
        raise ConfigError(str(p), "", f"cannot read: {exc.strerror}") from None
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "syntax"
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(str(p), where, f"invalid YAML: {problem}") from None


def load_file(cls: type[T], path: str | Path) -> T:
    """Load and validate one YAML file into ``cls``."""
    return from_mapping(cls, load_yaml(path), source=str(path))


def repo_config_dir() -> Path:
    """The shipped ``config/`` folder (next to the packages in a source checkout)."""
    return Path(__file__).resolve().parent.parent / "config"


def to_mapping(obj: Any) -> Any:
    """The inverse of :func:`from_mapping`: a config dataclass as plain YAML data (used to
    store the effective config in a log, so that the log alone can be replayed)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.value if isinstance(obj, str) else obj.name
    if isinstance(obj, tuple | list):
        return [to_mapping(v) for v in obj]
    if isinstance(obj, Mapping):
        return {str(k): to_mapping(v) for k, v in obj.items()}
    return obj

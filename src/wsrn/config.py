"""Typed dataclasses to and from plain dicts / TOML, with errors that name the field.

Every configuration object in wsrn is a (frozen) dataclass whose fields carry type
annotations from a small vocabulary: ``int``, ``float``, ``str``, ``bool``, ``tuple[float, ...]``,
fixed tuples, ``list[T]``/``tuple[T, ...]`` of dataclasses, ``Optional[T]``, ``Literal[...]``
and nested dataclasses. :func:`from_dict` checks every value against its annotation and
raises :class:`~wsrn.errors.ConfigError` naming the dotted path of the first bad value;
unknown keys are errors too (a typo must not be silently ignored). A dataclass may define
``validate(self)`` raising ``ValueError``; the message is prefixed with the path.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

import tomli_w

from wsrn._atomic import atomic_write
from wsrn.errors import ConfigError, PathError

__all__ = ["from_dict", "to_dict", "load_toml", "dump_toml", "save_toml", "merge", "atomic_write"]

T = TypeVar("T")


def _fail(path: str, msg: str) -> typing.NoReturn:
    raise ConfigError(f"{path or '<root>'}: {msg}")


def _convert(tp: Any, value: Any, path: str) -> Any:
    origin = get_origin(tp)
    args = get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        others = [a for a in args if a is not type(None)]
        if len(others) == 1:  # Optional[T]: T's own error, naming the field
            return _convert(others[0], value, path)
        errors = []
        for a in others:
            try:
                return _convert(a, value, path)
            except ConfigError as exc:
                errors.append(str(exc))
        _fail(path, f"no alternative of {tp} accepts {value!r}")
    if origin is Literal:
        if value not in args:
            _fail(path, f"must be one of {', '.join(map(repr, args))}, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp):
        if dataclasses.is_dataclass(value) and isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            _fail(path, f"expected a table, got {type(value).__name__}")
        return from_dict(tp, value, path)
    if tp is bool:
        if not isinstance(value, bool):
            _fail(path, f"expected true/false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            _fail(path, f"expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(path, f"expected a number, got {value!r}")
        try:
            value = float(value)
        except OverflowError:  # an integer beyond the float range
            _fail(path, f"expected a finite number, got an integer of {len(str(abs(value)))} digits")
        if not math.isfinite(value):
            _fail(path, f"expected a finite number, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            _fail(path, f"expected a string, got {value!r}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            _fail(path, f"expected a list, got {type(value).__name__}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                _fail(path, f"expected {len(args)} items, got {len(value)}")
            return tuple(_convert(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
        item = args[0] if args else Any
        items = [_convert(item, v, f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            _fail(path, f"expected a table, got {type(value).__name__}")
        kt, vt = args if args else (Any, Any)
        return {_convert(kt, k, path): _convert(vt, v, f"{path}.{k}") for k, v in value.items()}
    raise TypeError(f"unsupported annotation {tp!r} at {path}")  # a bug in wsrn, not user input


def from_dict(cls: type[T], data: dict[str, Any], path: str = "") -> T:
    """Build dataclass ``cls`` from a plain dict, checking every field.

    Parameters
    ----------
    cls : dataclass type
    data : dict
        Values as parsed from TOML/JSON. Missing fields take their defaults.
    path : str
        Dotted prefix used in error messages.

    Raises
    ------
    ConfigError
        Naming the first invalid, missing or unknown field.
    """
    if not isinstance(data, dict):
        _fail(path, f"expected a table, got {type(data).__name__}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        prefix = f"{path}." if path else ""
        _fail(f"{prefix}{unknown[0]}", f"unknown field (known: {', '.join(sorted(fields))})")
    kwargs = {}
    for name, f in fields.items():
        sub = f"{path}.{name}" if path else name
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], sub)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            _fail(sub, "missing required field")
    try:
        obj = cls(**kwargs)
    except (ValueError, TypeError) as exc:
        if isinstance(exc, ConfigError):
            raise
        msg = str(exc)
        # "tc_s: must be > 0" / "tc_s must be > 0" from a field's check: name the user's dotted field
        m = re.match(r"([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(?::\s*|\s+(?=must\b))", msg)
        if m and m.group(1).split(".")[0] in fields:
            _fail(f"{path}.{m.group(1)}" if path else m.group(1), msg[m.end():])
        _fail(path, msg)
    return obj


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return to_dict(value)
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def to_dict(obj: Any) -> dict[str, Any]:
    """Dataclass to a plain dict (TOML/JSON-ready); ``None`` fields are left out."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if v is None:
            continue
        out[f.name] = _plain(v)
    return out


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Deep-merge ``override`` into a copy of ``base`` (tables merge, other values replace)."""
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


#: The largest TOML file read (configs, scenarios, calibrations): 16 MiB.
MAX_TOML_BYTES = 16 * 1024 * 1024


def read_head(path: str | Path, n: int, what: str) -> bytes:
    """The first ``n`` bytes of a file; a missing, unreadable file or a folder is a
    :class:`~wsrn.errors.PathError` naming it (``what``: "a TOML file", "an image", ...)."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return fh.read(n)
    except FileNotFoundError:
        raise PathError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise PathError(f"{p}: is a folder, not {what}") from None
    except PermissionError:
        raise PathError(f"{p}: cannot be read (permission denied)") from None
    except OSError as exc:
        raise PathError(f"{p}: cannot be read ({exc.strerror or exc})") from None


def load_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; every failure is one typed error naming the file.

    A missing file, a folder, an unreadable or oversized file is a :class:`~wsrn.errors.PathError`;
    text that is not UTF-8 or not TOML is a :class:`~wsrn.errors.ConfigError` (with the position).
    """
    p = Path(path)
    raw = read_head(p, MAX_TOML_BYTES + 1, "a TOML file")
    if len(raw) > MAX_TOML_BYTES:
        raise PathError(f"{p}: larger than {MAX_TOML_BYTES // 2**20} MiB; not a wsrn TOML file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text (byte {exc.start}: {raw[exc.start:exc.start + 1]!r})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from None
    except ValueError as exc:  # tomllib's int(): an integer of more than 4300 digits
        raise ConfigError(f"{p}: invalid TOML: {str(exc).split(';')[0]}") from None
    except RecursionError:
        raise ConfigError(f"{p}: invalid TOML: nested too deeply") from None


def dump_toml(obj: Any) -> str:
    return tomli_w.dumps(to_dict(obj) if dataclasses.is_dataclass(obj) else obj)


def save_toml(obj: Any, path: str | Path) -> None:
    atomic_write(path, dump_toml(obj))

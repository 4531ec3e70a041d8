"""Typed reading of TOML tables into frozen dataclasses, and writing them back.

Each dataclass field is read from the table key of the same name; the field's
type annotation (float, int, str, bool, tuple[float, ...]) decides what is
accepted. Errors name the file, the dotted key and the fix. Nested dataclasses
are read from sub-tables. It cannot express unions or optional fields: every
field is required unless it has a default.

`to_toml` writes a dataclass as a TOML document that `from_table` reads back to an
equal value: numbers exactly (repr), nested dataclasses as sub-tables, tuples of
dataclasses as arrays of inline tables.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
import typing
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


def read_toml(path: Path, error: type[ValueError]) -> dict[str, Any]:
    """Parse a TOML file, turning I/O and syntax problems into `error`."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise error(f"{path}: file not found") from None
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None


def _describe(value: object) -> str:
    return f"{type(value).__name__} {value!r}"


def _coerce(value: Any, kind: Any, where: str, error: type[ValueError]) -> Any:
    origin = typing.get_origin(kind)
    if dataclasses.is_dataclass(kind):
        if not isinstance(value, dict):
            raise error(f"{where}: expected a table, got {_describe(value)}")
        return from_table(kind, value, where, error)  # type: ignore[arg-type]
    if origin is tuple:
        args = typing.get_args(kind)
        if not isinstance(value, list):
            raise error(f"{where}: expected an array, got {_describe(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]", error) for i, v in enumerate(value))
        if len(value) != len(args):
            raise error(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(
            _coerce(v, a, f"{where}[{i}]", error)
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise error(f"{where}: expected a number, got {_describe(value)}")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise error(f"{where}: expected an integer, got {_describe(value)}")
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise error(f"{where}: expected true or false, got {_describe(value)}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise error(f"{where}: expected a string, got {_describe(value)}")
        return value
    raise TypeError(f"unsupported field type {kind!r} at {where}")  # programming error


def from_table(cls: type[T], table: dict[str, Any], where: str, error: type[ValueError]) -> T:
    """Build dataclass `cls` from `table`; `where` prefixes error messages."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise error(
            f"{where}: unknown key(s) {', '.join(unknown)}; "
            f"known keys are {', '.join(sorted(fields))}"
        )
    kwargs: dict[str, Any] = {}
    for name, field in fields.items():
        key = f"{where}.{name}" if where else name
        if name not in table:
            has_default = (
                field.default is not dataclasses.MISSING
                or field.default_factory is not dataclasses.MISSING
            )
            if has_default:
                continue
            raise error(f"{key}: missing; add it (see the docstring of {cls.__name__})")
        kwargs[name] = _coerce(table[name], hints[name], key, error)
    try:
        obj = cls(**kwargs)
    except ValueError as exc:
        raise error(f"{where}: {exc}" if where else str(exc)) from None
    return obj


def toml_value(v: Any) -> str:
    """One TOML value: a bool, an int or float (exactly, repr), a string, a dataclass
    (an inline table) or a tuple or list of these (an array)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)  # inf and nan too: TOML has them
    if isinstance(v, str):
        # A TOML basic string: JSON's escapes, and DEL, which TOML also escapes.
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        items = (f"{f.name} = {toml_value(getattr(v, f.name))}" for f in dataclasses.fields(v))
        return "{ " + ", ".join(items) + " }"
    if isinstance(v, tuple | list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")  # programming error


def to_toml(obj: Any, skip: tuple[str, ...] = ("source_path",), header: str = "") -> str:
    """Dataclass `obj` as a TOML document (`header` as its comment lines), without the
    top-level fields named in `skip` (where a value says where it was read from)."""
    lines = [f"# {h}" if h else "#" for h in header.splitlines()]
    tables: list[tuple[str, Any]] = []

    def emit(o: Any, prefix: str, names: tuple[str, ...]) -> None:
        nested = []
        for f in dataclasses.fields(o):
            if f.name in names:
                continue
            v = getattr(o, f.name)
            if dataclasses.is_dataclass(v) and not isinstance(v, type):
                nested.append((f"{prefix}{f.name}", v))
            else:
                lines.append(f"{f.name} = {toml_value(v)}")
        tables.extend(nested)

    emit(obj, "", skip)
    while tables:
        name, v = tables.pop(0)
        lines += ["", f"[{name}]"]
        emit(v, f"{name}.", ())
    return "\n".join(lines) + "\n"

"""Writing a two-level TOML mapping ({section: {key: number | [numbers]}}), as a
calibration file is, with a comment header. Numbers are written exactly (repr)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def dumps_sections(data: Mapping[str, Mapping[str, Any]], header: Iterable[str] = ()) -> str:
    lines = [f"# {h}" if h else "#" for h in header]
    for section, body in data.items():
        lines += ["", f"[{section}]"]
        lines += [f"{key} = {_value(v)}" for key, v in body.items()]
    return "\n".join(lines).lstrip("\n") + "\n"

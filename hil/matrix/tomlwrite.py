"""Writing a two-level TOML mapping ({section: {key: number | [numbers]}}), as a
calibration file is, with a comment header. Values as plant_sim.tomlfields.toml_value
writes them (numbers exactly, repr)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from plant_sim.tomlfields import toml_value


def dumps_sections(data: Mapping[str, Mapping[str, Any]], header: Iterable[str] = ()) -> str:
    lines = [f"# {h}" if h else "#" for h in header]
    for section, body in data.items():
        lines += ["", f"[{section}]"]
        lines += [f"{key} = {toml_value(v)}" for key, v in body.items()]
    return "\n".join(lines).lstrip("\n") + "\n"

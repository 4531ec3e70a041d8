"""Matrix files: reading and checking one TOML file into a MatrixSpec.

    name = "smoke"                    # optional, default the file's stem
    description = "..."
    [defaults]                        # optional: one value for any axis
    speed_kmh = 40
    [sample]                          # optional: a seeded sample of the cases
    cases = 200
    seed = 1
    [[block]]                         # one or more; a block's cross product
    name = "speed x load"             # optional label
    speed_kmh = [30, 60, 100]         # an axis: a list of values (or one value)
    load = ["empty", 0.5, "loaded"]

An axis a block does not list takes its `[defaults]` value, else the built-in default
(hil.matrix.axes.AXES). Errors name the file and the key (`block[2].adhesion[1]`).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.matrix.axes import AXES, AXIS_NAMES
from hil.matrix.cases import Case, expand, sample
from hil.matrix.errors import MatrixError

MATRIX_DIR = Path(__file__).resolve().parent / "matrices"
TOP_KEYS = ("name", "description", "defaults", "sample", "block")


@dataclass(frozen=True, slots=True)
class SampleSpec:
    cases: int
    seed: int


@dataclass(frozen=True, slots=True)
class MatrixSpec:
    name: str
    description: str
    source: str  # what the user named: a shipped matrix's name, or the file's path
    blocks: tuple[dict[str, tuple[str, ...]], ...]
    sample: SampleSpec | None

    def all_cases(self) -> list[Case]:
        return expand(self.blocks)

    def cases(self, sample_spec: SampleSpec | None = None) -> list[Case]:
        """The cases to run: `sample_spec` (or the file's [sample]) applied, if any."""
        chosen = sample_spec if sample_spec is not None else self.sample
        everything = self.all_cases()
        if chosen is None or chosen.cases <= 0:
            return everything
        return sample(everything, chosen.cases, chosen.seed)


def list_matrices() -> list[str]:
    return sorted(p.stem for p in MATRIX_DIR.glob("*.toml"))


def resolve_matrix_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or "/" in name_or_path:
        return p
    return MATRIX_DIR / f"{name_or_path}.toml"


def _canon(path: Path, where: str, axis_name: str, value: Any) -> str:
    axis = next(a for a in AXES if a.name == axis_name)
    try:
        return axis.canon(value)
    except ValueError as exc:
        raise MatrixError(f"{path}: {where}: {exc}") from None


def _int(path: Path, where: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise MatrixError(f"{path}: {where}: expected an integer >= {lo}, got {value!r}")
    return value


def load_matrix(name_or_path: str) -> MatrixSpec:
    """Read a matrix by shipped name or path. Raises MatrixError naming file and key."""
    path = resolve_matrix_path(name_or_path)
    if not path.exists():
        raise MatrixError(
            f"{path}: no such matrix file; shipped matrices: {', '.join(list_matrices())}"
        )
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise MatrixError(f"{path}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise MatrixError(f"{path}: not valid TOML: {exc}") from None

    unknown = sorted(set(data) - set(TOP_KEYS))
    if unknown:
        raise MatrixError(
            f"{path}: unknown key(s) {', '.join(unknown)}; known keys are {', '.join(TOP_KEYS)}"
        )
    name = data.get("name", path.stem)
    description = data.get("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            raise MatrixError(f"{path}: {key}: expected a string, got {value!r}")

    defaults = {a.name: a.default for a in AXES}
    table = data.get("defaults", {})
    if not isinstance(table, dict):
        raise MatrixError(f"{path}: defaults: expected a table [defaults]")
    for key, value in table.items():
        if key not in AXIS_NAMES:
            raise MatrixError(
                f"{path}: defaults.{key}: unknown axis; axes are {', '.join(AXIS_NAMES)}"
            )
        defaults[key] = _canon(path, f"defaults.{key}", key, value)

    sample_spec = None
    if "sample" in data:
        st = data["sample"]
        if not isinstance(st, dict) or set(st) != {"cases", "seed"}:
            raise MatrixError(f"{path}: sample: expected a table with exactly cases and seed")
        sample_spec = SampleSpec(
            _int(path, "sample.cases", st["cases"], 1), _int(path, "sample.seed", st["seed"], 0)
        )

    raw_blocks = data.get("block")
    if not isinstance(raw_blocks, list) or not raw_blocks:
        raise MatrixError(f"{path}: block: missing; add at least one [[block]] of axes")
    blocks = []
    for i, raw in enumerate(raw_blocks):
        where = f"block[{i}]"
        if not isinstance(raw, dict):
            raise MatrixError(f"{path}: {where}: expected a table [[block]]")
        block: dict[str, tuple[str, ...]] = {k: (v,) for k, v in defaults.items()}
        for key, value in raw.items():
            if key == "name":
                continue
            if key not in AXIS_NAMES:
                raise MatrixError(
                    f"{path}: {where}.{key}: unknown axis; axes are {', '.join(AXIS_NAMES)}"
                )
            values = value if isinstance(value, list) else [value]
            if not values:
                raise MatrixError(f"{path}: {where}.{key}: empty list; give at least one value")
            canon = tuple(_canon(path, f"{where}.{key}[{j}]", key, v) for j, v in enumerate(values))
            if len(set(canon)) != len(canon):
                raise MatrixError(f"{path}: {where}.{key}: a value is listed twice")
            block[key] = canon
        blocks.append(block)
    source = name_or_path if path.parent == MATRIX_DIR else str(path)
    return MatrixSpec(name, description, source, tuple(blocks), sample_spec)

"""The calibration as a C header: the integer constants ``core.init`` derives, for the C core.

    python -m firmware.calibration --emit-c FILE [--calibration CAL.toml] [--debug]

writes a header defining ``WSP_CALIBRATION_CONSTS``, a designated initializer of
``wsp_core_consts_t`` (firmware/c/wsp_core.h) holding exactly the values of the
``CoreState`` that ``firmware.core.init`` returns for that calibration.  The float
conversion is done once, by ``init``; the C side never sees a calibration in
engineering units, so the two cores cannot disagree on a constant.

The list of constants is ``CoreState.__slots__`` (the constants are CoreState's own
fields, the changing state is inherited from CoreVars), and the C types are read from
the struct bodies of wsp_core.h (``c_struct``): a constant added to the Python core
that the C struct lacks, or a C field Python does not have, stops the emitter with an
error naming it.  ``c_struct`` is also what the tests build their ctypes mirror from.

What it cannot do: it reads only the simple declarations wsp_core.h is written in (one
``type name;`` or ``type name[N];`` per line, N a number or a macro of that file).
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

from firmware.state import CoreState

C_DIR = Path(__file__).resolve().parent / "c"
CORE_HEADER = C_DIR / "wsp_core.h"
CONSTS_STRUCT = "wsp_core_consts"
VARS_STRUCT = "wsp_core_vars"
INPUTS_STRUCT = "wsp_core_inputs"
OUTPUTS_STRUCT = "wsp_core_outputs"
INITIALIZER = "WSP_CALIBRATION_CONSTS"

C_INT_RANGE = {
    "uint8_t": (0, 0xFF),
    "uint16_t": (0, 0xFFFF),
    "uint32_t": (0, 0xFFFFFFFF),
    "int32_t": (-(1 << 31), (1 << 31) - 1),
    "int64_t": (-(1 << 63), (1 << 63) - 1),
}


class PortError(ValueError):
    """The C header and the Python core disagree, or a value does not fit its C type."""


class CField(NamedTuple):
    """One field of a C struct: name, fixed-width type, array length (0: a scalar)."""

    name: str
    ctype: str
    length: int


_DEFINE = re.compile(r"^#define\s+(\w+)\s+(\d+)\b", re.MULTILINE)
_FIELD = re.compile(r"^\s*(\w+)\s+(\w+)(?:\[(\w+)\])?\s*;")


def c_struct(tag: str, header: Path = CORE_HEADER) -> tuple[CField, ...]:
    """The fields of ``typedef struct TAG { ... }`` in ``header``, in order."""
    text = header.read_text()
    macros = {m.group(1): int(m.group(2)) for m in _DEFINE.finditer(text)}
    m = re.search(r"typedef struct " + re.escape(tag) + r" \{(.*?)\}", text, re.DOTALL)
    if m is None:
        raise PortError(f"{header.name}: no 'typedef struct {tag} {{' found")
    fields = []
    for line in m.group(1).splitlines():
        f = _FIELD.match(line)
        if f is None:
            continue
        ctype, name, n = f.groups()
        if ctype not in C_INT_RANGE:
            raise PortError(f"{header.name}: {tag}.{name} has type {ctype}, not a fixed width")
        length = 0 if n is None else int(n) if n.isdigit() else macros.get(n, -1)
        if length < 0:
            raise PortError(f"{header.name}: {tag}.{name}: array size {n} is not a #define")
        fields.append(CField(name, ctype, length))
    return tuple(fields)


def check_names(tag: str, py_names: Sequence[str], fields: Sequence[CField]) -> None:
    """Raise PortError unless the C struct has exactly the Python record's fields."""
    c_names = [f.name for f in fields]
    missing = [n for n in py_names if n not in c_names]
    extra = [n for n in c_names if n not in py_names]
    if missing or extra:
        raise PortError(
            f"{CORE_HEADER.name}: struct {tag} and the Python core differ: "
            f"missing in C {missing}, not in Python {extra}; add the field to both"
        )


def _literal(value: int, ctype: str, where: str) -> str:
    lo, hi = C_INT_RANGE[ctype]
    if not lo <= value <= hi:
        raise PortError(f"{where} = {value} does not fit {ctype}")
    if value == lo and lo < 0:
        return f"({value + 1} - 1)"  # the most negative value has no literal
    if ctype == "int64_t":
        return f"INT64_C({value})"
    if ctype == "uint32_t":
        return f"{value}u"
    return str(value)


def consts_initializer(st: CoreState) -> str:
    """``{ .field = value, ... }`` of wsp_core_consts_t from an initialised CoreState."""
    fields = c_struct(CONSTS_STRUCT)
    check_names(CONSTS_STRUCT, CoreState.__slots__, fields)
    parts = []
    for f in fields:
        value = getattr(st, f.name)
        if f.length:
            values = [int(x) for x in value]
            if len(values) > f.length:
                raise PortError(f"{f.name} has {len(values)} values, the C array {f.length}")
            items = ", ".join(_literal(x, f.ctype, f"{f.name}[{i}]") for i, x in enumerate(values))
            parts.append(f"    .{f.name} = {{{items}}}")
        else:
            parts.append(f"    .{f.name} = {_literal(int(value), f.ctype, f.name)}")
    return "{ \\\n" + ", \\\n".join(parts) + " \\\n}"


def emit_c(st: CoreState, source: str) -> str:
    """The header text for the constants of ``st`` (from ``core.init``), from ``source``."""
    body = consts_initializer(st)
    return (
        "/* Generated by `python -m firmware.calibration --emit-c` from "
        f"{source}: do not edit.\n"
        " * The integer constants firmware.core.init derives from that calibration, as\n"
        " * an initializer of wsp_core_consts_t (wsp_core.h):\n"
        f" *     static const wsp_core_consts_t cal = {INITIALIZER};\n"
        " *     wsp_core_init(&state, &cal);\n */\n"
        "#ifndef WSP_CALIBRATION_H\n#define WSP_CALIBRATION_H\n\n"
        '#include "wsp_core.h"\n\n'
        f'#define WSP_CALIBRATION_SOURCE "{source}"\n'
        f"#define {INITIALIZER} {body}\n\n"
        "#endif /* WSP_CALIBRATION_H */\n"
    )


def write_or_error(write: Callable[[], None], target: object, *errors: type[Exception]) -> int:
    """Run a generator's ``write``: 0 on success, else 2 and one ``error:`` line on stderr.

    A calibration, port (or one of ``errors``) problem prints its own message, which
    names the file and field; ``target`` that cannot be written, or an input that
    cannot be read, is named with the reason. The generators' commands share it."""
    from firmware.calibration import CalibrationError

    own: tuple[type[Exception], ...] = (CalibrationError, PortError, *errors)
    try:
        write()
    except own as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        reason = exc.strerror or str(exc)
        out = Path(str(target))
        if exc.filename is None or Path(exc.filename) in (out, *out.parents):
            print(f"error: {target}: cannot be written ({reason})", file=sys.stderr)
        else:  # an input the generator reads
            print(f"error: {exc.filename}: {reason}", file=sys.stderr)
        return 2
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The ``python -m firmware.calibration`` command; 0 on success, 2 with one error line."""
    from firmware.calibration import DEFAULT_PATH, load_calibration
    from firmware.core import init

    ap = argparse.ArgumentParser(
        prog="python -m firmware.calibration",
        description="Check a calibration file; with --emit-c, write its C header.",
    )
    ap.add_argument("--calibration", metavar="CAL.toml", help="default: the shipped one")
    ap.add_argument("--emit-c", metavar="FILE", help="write the C constants header here")
    ap.add_argument("--debug", action="store_true", help="constants of init(debug=True)")
    args = ap.parse_args(argv)
    path = Path(args.calibration) if args.calibration else DEFAULT_PATH

    def write() -> None:
        st = init(load_calibration(path), debug=args.debug)
        if args.emit_c is None:
            print(f"{path}: valid")
            return
        source = "firmware/calibration/default.toml" if args.calibration is None else path.name
        text = emit_c(st, source)
        out = Path(args.emit_c)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)

    return write_or_error(write, args.emit_c)


__all__ = [
    "CField",
    "PortError",
    "c_struct",
    "check_names",
    "consts_initializer",
    "emit_c",
    "write_or_error",
]

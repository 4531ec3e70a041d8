"""The golden vectors (tests/vectors/*.txt) replayed into the Python core, bit-exactly.

The files are parsed here from their documented format (tests/vectors/README.md), not
with the generator's code, as a C port would parse them.  For every file:

- the calibration named in the header (file + overrides) equals the header's values,
  and ``core.init(..., debug=True)`` derives the header's fixed-point constants;
- replaying the inputs into a fresh core reproduces every output field on every tick;
- replaying the first half, then the second half in a separate call with the same
  state object (new input/output records) gives the same outputs; a fresh core on the
  second half alone does not (the halves really depend on the carried state);
- the file is current: tools/gen_vectors.py regenerating the whole run in memory gives
  exactly the file's lines, header and every tick to the last.

And the synthetic file really holds the edge cases it is there for.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from firmware import faults as F
from firmware.calibration import Calibration, load_calibration
from firmware.core import CoreInputs, CoreOutputs, CoreState, init, step

ROOT = Path(__file__).resolve().parent.parent
VECTOR_DIR = ROOT / "tests" / "vectors"
FILES = sorted(VECTOR_DIR.glob("*.txt"))
HEX_DIGITS = {"uint8": 2, "uint16": 4, "uint32": 8, "int32": 8}
RANGES = {
    "uint8": (0, 0xFF),
    "uint16": (0, 0xFFFF),
    "uint32": (0, 0xFFFFFFFF),
    "int32": (-(1 << 31), (1 << 31) - 1),
}
REGEN = "run `.venv/bin/python tools/gen_vectors.py` (and commit the new tests/vectors/)"


def _gen() -> ModuleType:
    name = "gen_vectors"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / "gen_vectors.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


@dataclasses.dataclass
class Vectors:
    path: Path
    header: dict[str, str]
    header_lines: list[str]
    in_cols: list[tuple[str, str]]
    out_cols: list[tuple[str, str]]
    rows: list[tuple[list[int], list[int]]]  # (inputs, outputs) per tick

    def field(self, name: str, row: int) -> int:
        for i, (n, _) in enumerate(self.in_cols):
            if n == name:
                return self.rows[row][0][i]
        for i, (n, _) in enumerate(self.out_cols):
            if n == name:
                return self.rows[row][1][i]
        raise KeyError(name)

    def column(self, name: str) -> list[int]:
        return [self.field(name, i) for i in range(len(self.rows))]


def _parse_value(tok_dec: str, tok_hex: str, ctype: str, where: str) -> int:
    v = int(tok_dec, 10)
    lo, hi = RANGES[ctype]
    assert lo <= v <= hi, f"{where}: {v} outside {ctype}"
    digits = HEX_DIGITS[ctype]
    assert tok_hex.startswith("0x") and len(tok_hex) == 2 + digits, f"{where}: bad hex {tok_hex}"
    h = int(tok_hex, 16)
    if ctype == "int32" and h >= 1 << 31:
        h -= 1 << 32
    assert h == v, f"{where}: decimal {tok_dec} and hex {tok_hex} disagree"
    return v


def parse(path: Path) -> Vectors:
    lines = path.read_text().splitlines()
    header_lines = [ln for ln in lines if ln.startswith("#")]
    assert lines[: len(header_lines)] == header_lines, f"{path.name}: header not at the top"
    header: dict[str, str] = {}
    for ln in header_lines[1:]:
        key, _, value = ln[2:].partition(": ")
        header[key] = value
    assert header_lines[0].startswith("# wsp-core-vectors 1: "), path.name
    assert "tools/gen_vectors.py" in header["regenerate"]
    ins, _, outs = header["columns"].partition(" | ")
    in_cols = [tuple(c.split(":")) for c in ins.split()]
    out_cols = [tuple(c.split(":")) for c in outs.split()]
    n_tok = 2 * (len(in_cols) + len(out_cols)) + 1
    rows = []
    for i, ln in enumerate(lines[len(header_lines) :]):
        where = f"{path.name}:{len(header_lines) + i + 1}"
        toks = ln.split()
        assert len(toks) == n_tok, f"{where}: {len(toks)} tokens, expected {n_tok}"
        assert toks[2 * len(in_cols)] == "|", f"{where}: no '|' after the inputs"
        inp = [
            _parse_value(toks[2 * c], toks[2 * c + 1], ct, f"{where} {name}")
            for c, (name, ct) in enumerate(in_cols)
        ]
        base = 2 * len(in_cols) + 1
        out = [
            _parse_value(toks[base + 2 * c], toks[base + 2 * c + 1], ct, f"{where} {name}")
            for c, (name, ct) in enumerate(out_cols)
        ]
        rows.append((inp, out))
    return Vectors(path, header, header_lines, in_cols, out_cols, rows)  # type: ignore[arg-type]


def _override_value(base: Any, text: str) -> Any:
    if isinstance(base, str):
        return text.strip("'")
    if isinstance(base, tuple):
        return tuple(float(x) for x in text.split(","))
    if isinstance(base, int):
        return int(text)
    return float(text)


def calibration_of(v: Vectors) -> Calibration:
    cal = load_calibration(ROOT / v.header["calibration"])
    if v.header["calibration_overrides"] != "none":
        changes = {}
        for pair in v.header["calibration_overrides"].split():
            key, _, text = pair.partition("=")
            changes[key] = _override_value(getattr(cal, key), text)
        cal = dataclasses.replace(cal, **changes)
    for pair in v.header["calibration_values"].split():
        key, _, text = pair.partition("=")
        assert getattr(cal, key) == _override_value(getattr(cal, key), text), (v.path.name, key)
    return cal


def core_of(v: Vectors) -> CoreState:
    st = init(calibration_of(v), debug=True)
    constants = v.header["init"].partition("constants: ")[2]
    assert constants, v.path.name
    for pair in constants.split():
        key, _, text = pair.partition("=")
        have = getattr(st, key)
        want: Any = [int(x) for x in text.split(",")] if isinstance(have, list) else int(text)
        assert have == want, f"{v.path.name}: constant {key}: header {want}, init gives {have}"
    return st


IN_FIELDS = ("count", "edge", "sample", "valid")


def replay(st: CoreState, v: Vectors, start: int, stop: int) -> list[str]:
    """Step ``st`` through rows [start, stop) with new input/output records; return
    the mismatches ("line field: expected x, got y"), at most a few per tick."""
    inp, out = CoreInputs(), CoreOutputs()
    targets = {
        "count": inp.pulse_count,
        "edge": inp.edge_time_us,
        "sample": inp.sample_time_us,
        "valid": inp.valid,
    }
    bad: list[str] = []
    first_line = len(v.header_lines) + 1
    for r in range(start, stop):
        ins, outs = v.rows[r]
        for (name, _), value in zip(v.in_cols, ins, strict=True):
            if name == "k":
                continue
            targets[name.rstrip("0123456789")][int(name[-1])] = value
        step(st, inp, out)
        for (name, _), want in zip(v.out_cols, outs, strict=True):
            base = name.rstrip("0123456789")
            attr = {"no": "no_cmd", "nc": "nc_cmd", "pulse": "pulse_ms"}.get(base, base)
            got = getattr(out, attr)
            if isinstance(got, list):
                got = got[int(name[len(base) :])]
            if got != want:
                bad.append(f"{v.path.name}:{first_line + r} {name}: expected {want}, got {got}")
    return bad


def test_vector_files_are_the_generators_runs() -> None:
    gen = _gen()
    assert {p.stem for p in FILES} == {r.name for r in gen.RUNS}, (
        f"tests/vectors/ and tools/gen_vectors.py RUNS differ: {REGEN}"
    )
    required = {
        "paper-degraded-loaded",
        "paper-dry-loaded",
        "degraded-empty",
        "adhesion-drop-loaded",
        "synthetic-edge-cases",
    }
    assert required <= {p.stem for p in FILES}
    total = sum(p.stat().st_size for p in FILES)
    assert total < 1_100_000, f"vector files total {total} bytes: keep them under 1.1 MB"


@pytest.fixture(scope="module", params=FILES, ids=[p.stem for p in FILES])
def vectors(request: pytest.FixtureRequest) -> Vectors:
    v = parse(request.param)
    assert len(v.rows) >= 40, f"{v.path.name}: too short to mean much"
    return v


def test_header_and_sequence(vectors: Vectors) -> None:
    v = vectors
    k = v.column("k")
    assert k == list(range(len(k))), "k must count ticks from 0"
    assert v.column("tick") == [x & 0xFFFF for x in k]
    core_of(v)  # calibration and constants agree with the header


def test_replay_bit_exact(vectors: Vectors) -> None:
    st = core_of(vectors)
    bad = replay(st, vectors, 0, len(vectors.rows))
    assert not bad, f"{len(bad)} mismatching fields, first: {bad[:5]}"
    assert st.width_violations == 0


def test_replay_in_two_halves_carries_state(vectors: Vectors) -> None:
    n = len(vectors.rows)
    half = n // 2
    st = core_of(vectors)
    bad = replay(st, vectors, 0, half)
    bad += replay(st, vectors, half, n)
    assert not bad, f"split replay differs, first: {bad[:5]}"
    # Control: without the first half's state the second half comes out differently.
    fresh = core_of(vectors)
    assert replay(fresh, vectors, half, n), "second half did not depend on the carried state"


def test_vector_file_is_current(vectors: Vectors) -> None:
    gen = _gen()
    run = next(r for r in gen.RUNS if r.name == vectors.path.stem)
    lines = vectors.path.read_text().splitlines()
    new = gen.generate(run)  # the whole run, every tick
    n_header = len(vectors.header_lines)
    n = min(len(lines), len(new))
    names = ["k"] + [f"{name}" for name, _ in vectors.in_cols[1:]] + ["|"]
    names += [name for name, _ in vectors.out_cols]
    for i, (old_line, new_line) in enumerate(zip(lines[:n], new, strict=True)):
        if old_line == new_line:
            continue
        where = "header line " + old_line.partition(":")[0]
        if i >= n_header:
            a, b = old_line.split(), new_line.split()
            c = next((t for t in range(min(len(a), len(b))) if a[t] != b[t]), min(len(a), len(b)))
            col = names[c // 2] if c < 2 * len(vectors.in_cols) else names[(c + 1) // 2]
            got = b[c] if c < len(b) else "(missing)"
            want = a[c] if c < len(a) else "(missing)"
            where = f"tick {i - n_header}, column {col}: file {want}, now {got}"
        raise AssertionError(
            f"{vectors.path.name} is stale: line {i + 1} regenerates differently ({where}). "
            f"The core, calibration, plant or scenario changed; if that is intended, {REGEN}."
        )
    assert len(new) == len(lines), (
        f"{vectors.path.name} is stale (length): {len(lines) - n_header} ticks in the file, "
        f"{len(new) - n_header} regenerated; {REGEN} if the change is intended"
    )


def _count_deltas(v: Vectors, j: int) -> list[tuple[int, int]]:
    """(tick, new pulses) for consecutive valid readings of wheelset j."""
    cnt, val = v.column(f"count{j}"), v.column(f"valid{j}")
    return [
        (i, (cnt[i] - cnt[i - 1]) & 0xFFF)
        for i in range(1, len(cnt))
        if val[i] == 1 and val[i - 1] == 1 and cnt[i] <= 0xFFF and cnt[i - 1] <= 0xFFF
    ]


def test_synthetic_file_holds_its_edge_cases() -> None:
    v = parse(VECTOR_DIR / "synthetic-edge-cases.txt")
    n = len(v.rows)
    faults = v.column("faults")
    seen = 0
    for f in faults:
        seen |= f
    bits = [F.NOT_READY, F.INPUT_INVALID, F.INPUT_RANGE, F.WHEEL_RESEEDED, F.NO_VALID_WHEEL]
    # the safety layer's, where the core has them
    bits += [
        getattr(F, b) for b in ("WHEEL_STALE", "SAFETY_TIMER", "WHEEL_NO_RECOVERY") if hasattr(F, b)
    ]
    for bit in bits:
        assert seen & bit, F.describe(bit)
    assert seen & F.WHEEL_INVALID_MASK == F.WHEEL_INVALID_MASK  # every wheelset invalid once
    valids = {v.field(f"valid{j}", i) for i in range(n) for j in range(6)}
    assert {0, 1, 2} <= valids
    # 12-bit count wraps and 20-bit clock wraps on every wheelset
    for j in range(6):
        cnt, smp = v.column(f"count{j}"), v.column(f"sample{j}")
        ok = [i for i in range(1, n) if max(cnt[i - 1], cnt[i]) <= 0xFFF]
        assert any(cnt[i] < cnt[i - 1] for i in ok), f"no count wrap on wheelset {j}"
        ok = [i for i in range(1, n) if max(smp[i - 1], smp[i]) <= 0xFFFFF]
        assert any(smp[i] < smp[i - 1] for i in ok), f"no clock wrap on wheelset {j}"
    # a wheelset with no pulses for at least 20 consecutive ticks while others roll
    runs = []
    for j in range(6):
        r = best = 0
        for _, dc in _count_deltas(v, j):
            r = r + 1 if dc == 0 else 0
            best = max(best, r)
        runs.append(best)
    assert max(runs) >= 20
    # all bogie states the paper uses, and every Table 2 band plus the cut-off
    states = {v.field(f"bogie_state{b}", i) for i in range(n) for b in range(3)}
    assert {0, 1, 3} <= states
    cal = calibration_of(v)
    v_kmh = [x / 65536 * 3.6 for x in v.column("v_est")]
    for edge in (*cal.band_lower_kmh[1:], cal.cutoff_speed_kmh):
        assert max(v_kmh) > edge > min(v_kmh)
    assert max(v_kmh) > 100.0  # the top band

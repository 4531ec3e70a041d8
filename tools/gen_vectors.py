"""Golden vectors of the WSP controller core, for the C port to be held to.

Regenerate all (writes tests/vectors/*.txt, deterministic, no network, ~2 s):

    .venv/bin/python tools/gen_vectors.py

Check only (exit status 1 and the first differing line if a file is stale):

    .venv/bin/python tools/gen_vectors.py --check

Each file is one run of ``firmware.core`` from reset (``core.init(calibration,
debug=True)``), one tick a line, with the tick's inputs and outputs; the format is in
tests/vectors/README.md and in every file's header.  The runs (``RUNS`` below):

- closed-loop runs: the scenario of plant_sim/scenarios run in-process exactly as
  ``wsp sim --controller paper`` runs it (hil.offline.run, hil.paper_controller), the
  core's inputs being the plant's latched encoder readings.  Long runs are cut after
  their first ``max_ticks`` ticks (the file size; the cut is named in the header);
- ``synthetic-edge-cases``: an open-loop integer encoder model driving the core
  through 12-bit count wraps, 20-bit clock wraps, sample jitter, invalid readings
  (valid 0 and 2, out-of-width, self-contradictory and stale values, a gap longer than
  the 20-bit clock can span, all six invalid at once), a wheelset locking for 0.8 s, an
  encoder dying at speed, all wheelsets sliding (v_est on the a_min slope), a slide
  released for longer than the safety timer, every Table 2 band, the cut-off and more
  than 20 ticks of standstill.

``tests/test_core_vectors.py`` replays every file bit-exactly and checks that the
files are current.  When the core, the calibration, the plant or a scenario changes on
purpose, rerun this script and commit the new files with the change.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from firmware import core  # noqa: E402
from firmware.calibration import (  # noqa: E402
    ADAPTIVE_FIELDS,
    DEFAULT_PATH,
    PAPER_PATH,
    Calibration,
    load_calibration,
)
from firmware.state import ADAPTIVE_CONSTANTS, CoreInputs, CoreOutputs, CoreState  # noqa: E402

VECTOR_DIR = ROOT / "tests" / "vectors"
FORMAT_VERSION = "wsp-core-vectors 1"
REGENERATE = ".venv/bin/python tools/gen_vectors.py"
N_W = 6
N_B = 3

# --- columns -------------------------------------------------------------------------------
# (name, C type, meaning).  Each field is written as two tokens: decimal, then 0x-hex of
# the C type's full width (two's complement for int32).  A lone '|' token separates the
# inputs from the outputs.
CTYPE_HEX_DIGITS = {"uint8": 2, "uint16": 4, "uint32": 8, "int32": 8}
CTYPE_RANGE = {
    "uint8": (0, 0xFF),
    "uint16": (0, 0xFFFF),
    "uint32": (0, 0xFFFFFFFF),
    "int32": (-(1 << 31), (1 << 31) - 1),
}


def _group(name: str, n: int, ctype: str, meaning: str) -> list[tuple[str, str, str]]:
    return [(f"{name}{i}", ctype, meaning) for i in range(n)]


INPUT_COLUMNS: list[tuple[str, str, str]] = [
    ("k", "uint32", "tick index of the run (0 = first step after init)"),
    *_group("count", N_W, "uint16", "pulse_count, 12-bit wrapping pulses"),
    *_group("edge", N_W, "uint32", "edge_time_us, 20-bit wrapping us, encoder clock"),
    *_group("sample", N_W, "uint32", "sample_time_us, 20-bit wrapping us, encoder clock"),
    *_group("valid", N_W, "uint8", "valid, 1 = reading arrived and passed its checks"),
]
OUTPUT_COLUMNS: list[tuple[str, str, str]] = [
    *_group("no", N_B, "uint8", "no_cmd, NO solenoid, 1 = energised (closed)"),
    *_group("nc", N_B, "uint8", "nc_cmd, NC solenoid, 1 = energised (open)"),
    ("v_est", "int32", "Q16.16 m/s, estimated vehicle speed"),
    *_group("wheel_speed", N_W, "int32", "Q16.16 m/s, wheelset peripheral speed"),
    *_group("creep", N_W, "int32", "Q16 (65536 = 100 %), eq (14)"),
    *_group("bogie_state", N_B, "uint8", "0 OFF, 1 FILL, 2 HOLD, 3 RELEASE"),
    ("faults", "uint32", "bits of firmware.faults, this tick"),
    ("tick", "uint16", "CoreOutputs.tick, wrapping"),
    *_group("pulse", N_B, "uint8", "pulse_ms, ms of the fill or release before the bogie holds"),
]
COLUMNS = INPUT_COLUMNS + OUTPUT_COLUMNS
N_INPUT_FIELDS = len(INPUT_COLUMNS)  # 25
N_OUTPUT_FIELDS = len(OUTPUT_COLUMNS)  # 27
N_TOKENS = 2 * len(COLUMNS) + 1  # 105, with the '|'


def fmt_field(value: int, ctype: str) -> str:
    """'dec 0xhex' of one field; raises if the value does not fit its C type."""
    lo, hi = CTYPE_RANGE[ctype]
    if value.__class__ is not int or not lo <= value <= hi:
        raise ValueError(f"{value!r} does not fit {ctype}")
    digits = CTYPE_HEX_DIGITS[ctype]
    return f"{value} 0x{value & ((1 << (4 * digits)) - 1):0{digits}x}"


def row_of(k: int, inp: CoreInputs, out: CoreOutputs) -> tuple[int, ...]:
    """One tick's fields in column order."""
    return (
        k,
        *inp.pulse_count,
        *inp.edge_time_us,
        *inp.sample_time_us,
        *inp.valid,
        *out.no_cmd,
        *out.nc_cmd,
        out.v_est,
        *out.wheel_speed,
        *out.creep,
        *out.bogie_state,
        out.faults,
        out.tick,
        *out.pulse_ms,
    )


def format_row(row: Sequence[int]) -> str:
    if len(row) != len(COLUMNS):
        raise ValueError(f"row has {len(row)} fields, expected {len(COLUMNS)}")
    toks = [fmt_field(v, c[1]) for v, c in zip(row[:N_INPUT_FIELDS], INPUT_COLUMNS, strict=True)]
    toks.append("|")
    toks += [fmt_field(v, c[1]) for v, c in zip(row[N_INPUT_FIELDS:], OUTPUT_COLUMNS, strict=True)]
    return " ".join(toks)


# --- runs ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    name: str  # file stem
    kind: str  # "closed_loop" or "synthetic"
    description: str
    scenario: str = ""  # plant_sim/scenarios name or MATRIX:CASE (closed loop)
    initial_speed_kmh: float | None = None  # override of the scenario's (closed loop)
    max_ticks: int | None = None  # cut the run after this many ticks
    logic: str = "paper"  # "paper" (paper.toml) or "adaptive" (default.toml)

    @property
    def calibration_path(self) -> Path:
        return PAPER_PATH if self.logic == "paper" else DEFAULT_PATH


RUNS: tuple[Run, ...] = (
    Run(
        "paper-degraded-loaded",
        "closed_loop",
        "the paper's case (Figures 9-12); every release of the run lies in the first 130 ticks",
        scenario="paper-degraded-loaded",
        max_ticks=130,
    ),
    Run(
        "paper-dry-loaded",
        "closed_loop",
        "dry rail: seeding, NOT_READY, brake build-up, never a release",
        scenario="paper-dry-loaded",
        max_ticks=50,
    ),
    Run(
        "degraded-empty",
        "closed_loop",
        "empty wagon on degraded rail: frequent releases on all bogies",
        scenario="degraded-empty",
        max_ticks=100,
    ),
    Run(
        "adhesion-drop-loaded",
        "closed_loop",
        "dry rail turning degraded from 200 m: releases start mid-run",
        scenario="adhesion-drop-loaded",
        max_ticks=150,
    ),
    Run(
        "degraded-empty-40kmh",
        "closed_loop",
        "degraded-empty from 40 km/h, whole run to standstill: the 30-70, 12-30 and 0-12 km/h"
        " bands and the 3 km/h cut-off in closed loop",
        scenario="degraded-empty",
        initial_speed_kmh=40.0,
    ),
    Run(
        "synthetic-edge-cases",
        "synthetic",
        "open-loop integer encoders: count and clock wraps, jitter, invalid, out-of-width and"
        " contradictory and stale readings, long gap and re-seed, a 0.8 s lock, a dead encoder,"
        " all wheels sliding,"
        " all six invalid, a release longer than the safety timer, every band, cut-off,"
        " 26 ticks of standstill",
    ),
)


ADAPTIVE_RUNS: tuple[Run, ...] = (
    Run(
        "adaptive-paper-degraded-loaded",
        "closed_loop",
        "the paper's case under the adaptive logic: runaways, release pulses, holds, stepped"
        " re-application",
        scenario="paper-degraded-loaded",
        max_ticks=120,
        logic="adaptive",
    ),
    Run(
        "adaptive-paper-dry-loaded",
        "closed_loop",
        "dry rail under the adaptive logic: learning until the brake, never a valve",
        scenario="paper-dry-loaded",
        max_ticks=40,
        logic="adaptive",
    ),
    Run(
        "adaptive-drop-45kmh",
        "closed_loop",
        "beyond-programme case 4feda55f3b5b (loaded, 45 km/h, dry rail turning degraded at"
        " 60 m): the leading bogie's runaway from the full application, the anticipated"
        " release of the other two, and the last bogie holding, without a step, until the"
        " wagon has travelled two bogie pitches",
        scenario="beyond-programme:4feda55f3b5b",
        max_ticks=95,
        logic="adaptive",
    ),
    Run(
        "adaptive-synthetic",
        "synthetic_adaptive",
        "open-loop integer encoders with worn wheels (radii 1.8 % to -2.4 % off the"
        " calibration): 13 s of coasting (learning, the running-mean start, factors learned),"
        " braking with a slide below the limit (runaway, pulse, hold, stepped re-application,"
        " the target moving), both wheelsets of a bogie sliding, a lock, lost and stale"
        " readings, a wheel beyond the band (clamped), an encoder dying at speed, the"
        " cut-off and standstill",
        logic="adaptive",
    ),
    Run(
        "adaptive-restart-locked",
        "restart_adaptive",
        "open-loop integer encoders: power-up on a wagon at 20 m/s with every wheel locked"
        " (no pulses, readings bound the speeds below the cut-off), the power-up probe"
        " venting bogie 1, its wheels spinning up (v_est from them), bogies 2 and 3"
        " released on creep and recovering, the probe's end and the re-application",
        logic="adaptive",
    ),
)
RUNS = RUNS + ADAPTIVE_RUNS


class _Enough(Exception):
    """Raised by the recorder to end a closed-loop run after max_ticks ticks."""


class _Recorder:
    """A ValveController wrapping PaperController; records each tick's row."""

    def __init__(self, pc: object, max_ticks: int | None) -> None:
        self.pc = pc
        self.max_ticks = max_ticks
        self.rows: list[tuple[int, ...]] = []

    def tick(self, k: int, encoders: object, no_cmd: list[int], nc_cmd: list[int]) -> None:
        if self.max_ticks is not None and len(self.rows) >= self.max_ticks:
            raise _Enough
        pc = self.pc
        pc.tick(k, encoders, no_cmd, nc_cmd)  # type: ignore[attr-defined]
        board = pc.board  # type: ignore[attr-defined]
        self.rows.append(row_of(k, board.inputs, board.outputs))


def closed_loop_rows(run: Run, max_ticks: int | None) -> tuple[Calibration, list[tuple[int, ...]]]:
    from hil.matrix.build import scenario_and_wagon
    from hil.offline import run as run_offline
    from hil.paper_controller import PaperController

    sc, params = scenario_and_wagon(run.scenario)
    if run.initial_speed_kmh is not None:
        sc = dataclasses.replace(sc, initial_speed_kmh=run.initial_speed_kmh)
    pc = PaperController.from_scenario(sc, str(run.calibration_path), debug=True)
    rec = _Recorder(pc, max_ticks)
    try:
        run_offline(params, sc, rec)  # type: ignore[arg-type]
    except _Enough:
        pass
    return pc.board.calibration, rec.rows


# --- synthetic sequence ------------------------------------------------------------------------
SYN_RADII = (0.46, 0.455, 0.45, 0.46, 0.44, 0.47)
SYN_PPR = 100
SYN_CLOCK_OFFSET = (1_048_000, 524_288, 1_048_575, 3, 777_777, 1_000_000)
SYN_COUNT_OFFSET = (4090, 4095, 0, 2048, 4000, 1)
SYN_T0_US = 1_000_000  # plant time of tick 0 (encoders powered up at 0)
SYN_TICK_US = 100_000
SYN_JITTER_US = 8_000  # samples latched 0..8 ms before the tick
SYN_TICKS = 240
MICRO = 1_000_000  # position unit: 1e-6 pulse


class _Lcg:
    """64-bit LCG (Knuth MMIX): deterministic on every platform and Python version."""

    def __init__(self, seed: int) -> None:
        self.x = seed & 0xFFFFFFFFFFFFFFFF

    def below(self, n: int) -> int:
        self.x = (self.x * 6364136223846793005 + 1442695040888963407) & 0xFFFFFFFFFFFFFFFF
        return (self.x >> 33) % n


class _IntEncoder:
    """One encoder in integers: rate piecewise constant per segment, in micro-pulses per
    microsecond (= pulses per second); edges at exact (ceiling) microseconds."""

    def __init__(self, clock_offset: int, count_offset: int, phase: int) -> None:
        self.clock_offset = clock_offset
        self.count_offset = count_offset
        self.seg_t = [0]  # start time of each segment, us
        self.seg_pos = [phase]  # position at the segment start, micro-pulses
        self.seg_rate = [0]  # rate of each segment, pulses per second
        self.phase = phase

    def set_rate(self, t_us: int, rate: int) -> None:
        """From t_us on (>= the last segment start), move at ``rate`` pulses per second."""
        pos = self.position(t_us)
        if t_us == self.seg_t[-1]:
            self.seg_rate[-1] = rate
            return
        self.seg_t.append(t_us)
        self.seg_pos.append(pos)
        self.seg_rate.append(rate)

    def _segment(self, t_us: int) -> int:
        i = len(self.seg_t) - 1
        while self.seg_t[i] > t_us:
            i -= 1
        return i

    def position(self, t_us: int) -> int:
        i = self._segment(t_us)
        return self.seg_pos[i] + self.seg_rate[i] * (t_us - self.seg_t[i])

    def time_of(self, pos: int) -> int:
        """First microsecond at which the position reaches ``pos`` (> the phase)."""
        i = len(self.seg_t) - 1
        while self.seg_pos[i] >= pos:
            i -= 1
        rate = self.seg_rate[i]
        return self.seg_t[i] + -(-(pos - self.seg_pos[i]) // rate)

    def read(self, t_us: int) -> tuple[int, int, int]:
        pulses = self.position(t_us) // MICRO
        if pulses * MICRO <= self.phase:
            t_edge = 0  # no edge since power-up
        else:
            t_edge = min(t_us, self.time_of(pulses * MICRO))
        mask = (1 << 20) - 1
        return (
            (pulses + self.count_offset) & 0xFFF,
            (t_edge + self.clock_offset) & mask,
            (t_us + self.clock_offset) & mask,
        )


Tamper = Callable[[int, int, list[int], int], None]


def _no_tamper(k: int, j: int, reading: list[int], prev_sample: int) -> None:
    """Every reading as the encoder latched it."""


def open_loop_rows(
    cal: Calibration,
    seed: int,
    radii: Sequence[float],
    ticks: int,
    speed: Callable[[int], float],
    creep: Callable[[int, int], float],
    tamper: Tamper = _no_tamper,
) -> list[tuple[int, ...]]:
    """``ticks`` ticks of the core from init on the integer encoders: wheelset j of
    true radius ``radii[j]`` runs at ``speed(k) * (1 - creep(j, k))`` over tick k, its
    reading latched up to SYN_JITTER_US before the tick and then passed through
    ``tamper(k, j, reading, previous sample time)`` ([count, edge, sample, valid])."""
    st = core.init(cal, debug=True)
    inp, out = CoreInputs(), CoreOutputs()
    rng = _Lcg(seed)
    pitch_um = [2.0 * math.pi * r / SYN_PPR * 1e6 for r in radii]
    encs = [
        _IntEncoder(SYN_CLOCK_OFFSET[j], SYN_COUNT_OFFSET[j], rng.below(MICRO)) for j in range(N_W)
    ]
    rows = []
    last_sample = [0] * N_W
    for k in range(ticks):
        t_k = SYN_T0_US + k * SYN_TICK_US
        v = speed(k)
        for j in range(N_W):
            # The speed that holds over (t_{k-1}, t_k], as a whole pulse rate per second.
            rate = int(round(v * (1.0 - creep(j, k)) * 1e6 / pitch_um[j]))
            encs[j].set_rate(0 if k == 0 else t_k - SYN_TICK_US, rate)
        for j in range(N_W):
            t_s = t_k - rng.below(SYN_JITTER_US + 1)
            reading = [*encs[j].read(t_s), 1]
            tamper(k, j, reading, last_sample[j])
            last_sample[j] = reading[2]
            inp.pulse_count[j], inp.edge_time_us[j], inp.sample_time_us[j], inp.valid[j] = reading
        core.step(st, inp, out)
        rows.append(row_of(k, inp, out))
    return rows


def _vehicle_speed(k: int) -> float:
    """m/s at tick k: +0.5 m/s^2 for 1 s, then -1.45 m/s^2 to standstill (then 0)."""
    if k <= 10:
        return 29.0 + 0.05 * k
    return max(0.0, 29.5 - 0.145 * (k - 10))


def _creep(j: int, k: int) -> float:
    """Imposed slide of wheelset j at tick k (0 = rolling, 1 = locked)."""
    c = 0.0
    if j == 0 and 30 <= k < 46:  # bogie 0: one wheelset slides to 6 % and recovers
        c = 0.06 * min(k - 29, 46 - k) / 8.0
    if j == 2 and 60 <= k < 76:  # bogie 1: wheelset 2 locks within 0.4 s, for 0.8 s
        c = min(1.0, (k - 59) / 4.0, (76 - k) / 4.0)
    if j == 3 and 60 <= k < 76:
        c = 0.03
    if j == 3 and k >= 185:  # bogie 1: wheelset 3's encoder dies at speed (no pulses)
        c = 1.0
    if 100 <= k < 111:  # every wheelset slides at 20 %: v_est on the a_min slope
        c = max(c, 0.2 * min(1.0, (k - 99) / 3.0))
    if j in (4, 5) and 125 <= k:  # bogie 2: both slide on, released for 8 s (safety timer)
        c = 0.05
    if j == 0 and 140 <= k < 165:  # bogie 0: wheelset 0 "slides" beside a rolling partner
        c = max(c, 0.05)  # for 2.5 s: release does not free it (no-recovery check)
    return c


def _tamper(k: int, j: int, reading: list[int], prev_sample: int) -> None:
    """Invalid and abnormal readings. reading = [count, edge, sample, valid], in place."""
    if j == 5 and k < 12:  # never seen for longer than the clock spans: seeded late
        reading[3] = 0
    if j == 1 and k % 17 == 5:  # single lost readings
        reading[3] = 0
    if j == 4 and k == 57:  # valid neither 0 nor 1: unusable
        reading[3] = 2
    if 120 <= k < 123:  # all six lost: v_est extrapolated
        reading[3] = 0
    if j == 4 and 60 <= k < 70:  # gap of 10 ticks (> max_gap_ticks): re-seed
        reading[3] = 0
    if k == 160 and j == 0:
        reading[0] = 4096  # count out of its 12 bits
    if k == 161 and j == 1:
        reading[1] = 1 << 20  # edge time out of its 20 bits
    if k == 162 and j == 2:
        reading[2] = 0xFFFFFFFF  # sample time out of its 20 bits
    if k == 163 and j == 3:
        reading[1] = (reading[2] + 500) & 0xFFFFF  # latest edge after the sample
    if k == 164 and j == 0:
        reading[2] = prev_sample  # sample time not advancing (a stale latch)
    if k == 230 and j == 1:
        reading[2] = prev_sample  # the same at standstill


def synthetic_calibration(path: Path = PAPER_PATH) -> Calibration:
    return dataclasses.replace(
        load_calibration(path), wheel_radius_m=SYN_RADII, pulses_per_rev=SYN_PPR
    )


def synthetic_rows(max_ticks: int | None) -> tuple[Calibration, list[tuple[int, ...]]]:
    cal = synthetic_calibration()
    n = SYN_TICKS if max_ticks is None else min(SYN_TICKS, max_ticks)
    return cal, open_loop_rows(cal, 20240607, SYN_RADII, n, _vehicle_speed, _creep, _tamper)


# Adaptive synthetic run: the same integer encoders, true radii off the calibrated ones.
SYN_WEAR = (0.012, -0.024, 0.018, -0.006, 0.0, 0.009)  # true radius / calibrated - 1
SYN_AD_TICKS = 340


def _ad_vehicle_speed(k: int) -> float:
    """m/s at tick k: 20 m/s coasting for 13 s, then -1.0 m/s^2 to standstill."""
    if k <= 130:
        return 20.0
    return max(0.0, 20.0 - 0.1 * (k - 130))


def _ad_creep(j: int, k: int) -> float:
    c = 0.0
    if j == 0 and 150 <= k < 166:  # a slide to 8 % and back: runaway, pulse, hold
        c = 0.08 * min(k - 149, 166 - k) / 8.0
    if j in (2, 3) and 180 <= k < 200:  # both wheelsets of bogie 1
        c = 0.12 * min(k - 179, 200 - k) / 10.0
    if j == 4 and 215 <= k < 225:  # a lock for 0.6 s
        c = min(1.0, (k - 214) / 2.0, (225 - k) / 2.0)
    if j == 3 and k >= 300:  # wheelset 3's encoder dies at speed
        c = 1.0
    return c


def _ad_tamper(k: int, j: int, reading: list[int], prev_sample: int) -> None:
    if j == 1 and k % 23 == 7 and k > 140:  # single lost readings while braking
        reading[3] = 0
    if j == 5 and 40 <= k < 43:  # lost while coasting: learning pauses
        reading[3] = 0
    if k == 250 and j == 2:
        reading[2] = prev_sample  # a stale latch: wheelset judged faulty


def synthetic_adaptive_rows(max_ticks: int | None) -> tuple[Calibration, list[tuple[int, ...]]]:
    cal = synthetic_calibration(DEFAULT_PATH)
    true_r = [SYN_RADII[j] * (1.0 + SYN_WEAR[j]) for j in range(N_W)]
    true_r[4] = SYN_RADII[4] * 1.04  # beyond the band: clamped (FACTOR_OUT_OF_BAND)
    n = SYN_AD_TICKS if max_ticks is None else min(SYN_AD_TICKS, max_ticks)
    rows = open_loop_rows(cal, 20261215, true_r, n, _ad_vehicle_speed, _ad_creep, _ad_tamper)
    return cal, rows


# Adaptive restart run: the board powers up with every wheel locked on a moving wagon.
RESTART_TICKS = 90
RESTART_SPIN_TICK = (12, 12, 24, 24, 26, 26)  # tick each wheelset starts to spin up


def _restart_vehicle_speed(k: int) -> float:
    """m/s at tick k: 20 m/s, decelerating at 0.5 m/s^2 (low rail)."""
    return 20.0 - 0.05 * k


def _restart_creep(j: int, k: int) -> float:
    """Locked until the wheelset's spin-up tick, then to 2 % creep over 5 ticks."""
    t = k - RESTART_SPIN_TICK[j]
    if t < 0:
        return 1.0
    return max(0.02, 1.0 - 0.98 * t / 5.0)


def restart_adaptive_rows(max_ticks: int | None) -> tuple[Calibration, list[tuple[int, ...]]]:
    cal = synthetic_calibration(DEFAULT_PATH)
    n = RESTART_TICKS if max_ticks is None else min(RESTART_TICKS, max_ticks)
    rows = open_loop_rows(cal, 20261217, SYN_RADII, n, _restart_vehicle_speed, _restart_creep)
    return cal, rows


# --- files -----------------------------------------------------------------------------------
CAL_FIELDS = tuple(f.name for f in dataclasses.fields(Calibration))
"""Every calibration field, in the dataclass's order (an adaptive run's header lists
them all)."""
PAPER_FIELDS = tuple(f for f in CAL_FIELDS if f not in ADAPTIVE_FIELDS)
"""The fields a paper-logic run's header lists: not the [adaptive] ones, which that
logic never reads (so that the adaptive logic's calibration never touches its files)."""

CONSTANTS = (
    "k_pulse",
    "tick_us",
    "max_gap_ticks",
    "amin_dt",
    "cutoff",
    "band_lower",
    "threshold",
    "n_bands",
    # safety constants (firmware.safety), listed when the core has them
    "safety_ticks",
    "jump_max",
    "zero_speed",
    "zero_ticks",
    "norec_ticks",
    "min_advance_us",
)
"""Fixed-point constants ``core.init`` derives (CoreState), written to the header."""


def _value_text(v: object) -> str:
    if isinstance(v, tuple):
        return ",".join(repr(x) for x in v)
    return repr(v)


def constants_text(st: CoreState, logic: str = "paper") -> str:
    parts = []
    names = CONSTANTS + ADAPTIVE_CONSTANTS if logic == "adaptive" else CONSTANTS
    for name in names:
        if not hasattr(st, name):
            continue
        v = getattr(st, name)
        text = ",".join(str(x) for x in v) if isinstance(v, list) else str(int(v))
        parts.append(f"{name}={text}")
    return " ".join(parts)


def header(run: Run, cal: Calibration) -> list[str]:
    base = load_calibration(run.calibration_path)
    fields = CAL_FIELDS if run.logic == "adaptive" else PAPER_FIELDS
    overrides = [
        f"{f}={_value_text(getattr(cal, f))}" for f in fields if getattr(cal, f) != getattr(base, f)
    ]
    st = core.init(cal, debug=True)
    if run.kind == "closed_loop":
        what = f"closed loop, scenario {run.scenario} (plant_sim/scenarios/{run.scenario}.toml)"
        if run.initial_speed_kmh is not None:
            what += f" with initial_speed_kmh = {run.initial_speed_kmh}"
        what += f", as wsp sim --controller {run.logic} runs it"
        if run.max_ticks is not None:
            what += f"; first {run.max_ticks} ticks only"
    else:
        what = "open loop, integer encoder model in tools/gen_vectors.py"
        if run.logic == "adaptive":
            what += " (true radii off the calibrated ones: SYN_WEAR)"
    cal_path = run.calibration_path.relative_to(ROOT).as_posix()
    cols = " ".join(f"{name}:{ctype}" for name, ctype, _ in INPUT_COLUMNS)
    cols += " | " + " ".join(f"{name}:{ctype}" for name, ctype, _ in OUTPUT_COLUMNS)
    return [
        f"# {FORMAT_VERSION}: {run.name}",
        f"# run: {what}: {run.description}",
        f"# regenerate: {REGENERATE}",
        f"# calibration: {cal_path}",
        "# calibration_overrides: " + (" ".join(overrides) if overrides else "none"),
        "# calibration_values: " + " ".join(f"{f}={_value_text(getattr(cal, f))}" for f in fields),
        f"# init: core.init(calibration, debug=True); constants: {constants_text(st, run.logic)}",
        "# line: one tick; each field is 2 tokens, decimal then 0x-hex of its C type's width"
        " (int32 in two's complement); a lone '|' token between inputs and outputs;"
        f" {N_TOKENS} tokens per line",
        "# formats: count 12-bit wrapping pulses; edge, sample 20-bit wrapping us (encoder"
        " clock); v_est, wheel_speed Q16.16 m/s (65536 = 1 m/s); creep Q16 (65536 = 100 %);"
        " bogie_state 0 OFF 1 FILL 2 HOLD 3 RELEASE; faults firmware/faults.py bits",
        f"# columns: {cols}",
    ]


def generate(run: Run, max_ticks: int | None = None) -> list[str]:
    """The file's lines (no trailing newlines): header, then one line per tick.

    ``max_ticks`` stops the run early (a quick look at a run's start); the header
    does not depend on it, so the result is the first lines of the full file. The
    staleness check (tests/test_core_vectors.py, ``--check``) regenerates every tick.
    """
    limit = run.max_ticks
    if max_ticks is not None:
        limit = max_ticks if limit is None else min(limit, max_ticks)
    if run.kind == "closed_loop":
        cal, rows = closed_loop_rows(run, limit)
    elif run.kind == "synthetic":
        cal, rows = synthetic_rows(limit)
    elif run.kind == "synthetic_adaptive":
        cal, rows = synthetic_adaptive_rows(limit)
    elif run.kind == "restart_adaptive":
        cal, rows = restart_adaptive_rows(limit)
    else:
        raise ValueError(f"unknown run kind {run.kind!r}")
    return header(run, cal) + [format_row(r) for r in rows]


def path_of(run: Run) -> Path:
    return VECTOR_DIR / f"{run.name}.txt"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="compare, do not write")
    args = ap.parse_args(argv)
    stale = 0
    total = 0
    for run in RUNS:
        text = "\n".join(generate(run)) + "\n"
        p = path_of(run)
        total += len(text)
        if args.check:
            old = p.read_text() if p.exists() else ""
            if old != text:
                stale += 1
                print(f"stale: {p.relative_to(ROOT)}")
            continue
        VECTOR_DIR.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
        n = sum(1 for line in text.splitlines() if not line.startswith("#"))
        print(f"wrote {p.relative_to(ROOT)}: {n} ticks, {len(text) / 1024:.0f} KiB")
    if args.check:
        if stale:
            print(f"{stale} file(s) stale: run {REGENERATE}")
            return 1
        print("all vector files current")
        return 0
    print(f"total {total / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())

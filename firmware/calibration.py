"""Calibration of the controller core: a typed TOML file into a frozen dataclass.

``load_calibration(path=None)`` reads ``firmware/calibration/default.toml`` (or ``path``),
checks every field's type, unit range and consistency, and returns a ``Calibration``.
Any problem raises ``CalibrationError`` (a ValueError) naming the file, the field, what
is wrong and how to fix it.  The values stay in SI/engineering units here; they are
converted to fixed point once, in ``firmware.core.init``.

This module does file I/O and is therefore not part of the pure core; the core only
reads the attributes of the dataclass.  It cannot check that the values are *right*
for a vehicle (e.g. that a radius matches the wheel actually fitted), only that they
are plausible and that their fixed-point forms fit their C types.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from can_dbc.controller import pulse_max_ms, pulse_step_ms
from firmware.state import N_BOGIES, N_WHEELSETS

MAX_BANDS = 8

DEFAULT_PATH = Path(__file__).resolve().parent / "calibration" / "default.toml"
PAPER_PATH = Path(__file__).resolve().parent / "calibration" / "paper.toml"
"""The paper's logic as published (``[logic] mode = "paper"``), bit for bit."""

MODES = ("paper", "adaptive")
"""``[logic] mode``: which logic ``firmware.core.step`` runs (firmware.core, MODE_*)."""

CALIBRATION_OF = {"paper": PAPER_PATH, "adaptive": DEFAULT_PATH}
"""The calibration file a controller named ``paper`` or ``adaptive`` runs when none is
given (``wsp sim``, ``wsp hil``, ``wsp replay``, the firmware process)."""


def calibration_path(controller: str, path: str | Path | None = None) -> Path:
    """``path`` if given, else the controller's file (CALIBRATION_OF; any other name,
    e.g. ``off``, gets the default calibration)."""
    if path is not None:
        return Path(path)
    return CALIBRATION_OF.get(controller, DEFAULT_PATH)


class CalibrationError(ValueError):
    """A calibration file (or mapping) that cannot be used.

    Attributes: ``source`` (file path or description), ``field`` ("section.key", or ""
    for the whole file), ``problem`` and ``fix`` (plain sentences).
    """

    def __init__(self, source: str, field: str, problem: str, fix: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        self.fix = fix
        where = f"{source}: field '{field}'" if field else source
        super().__init__(f"{where}: {problem}; fix: {fix}")


@dataclass(frozen=True)
class Calibration:
    """Controller calibration in engineering units (see default.toml for the sources)."""

    pulses_per_rev: int
    """pulses/rev, encoder of every wheelset (100; docs/physics.md, "Encoders")."""
    wheel_radius_m: tuple[float, ...]
    """m, rolling radius of wheelsets 0..5. Source: 920 mm wheels (docs/physics.md)."""
    tick_period_s: float
    """s, controller tick period (nominal dt of eq 16-17). Source: paper sec. 2 (10 Hz)."""
    a_min_mps2: float
    """m/s^2, a_min of eq (16)-(17), negative. Source: paper sec. 3 (-1.5)."""
    cutoff_speed_kmh: float
    """km/h, WSP off below this v_est. Source: paper sec. 3, UIC (3 km/h)."""
    band_lower_kmh: tuple[float, ...]
    """km/h, lower edge of each v_est band, first 0, increasing. Source: Table 2."""
    creep_threshold_pct: tuple[float, ...]
    """%, reference creep per band (release above it). Source: Table 2."""
    safety_timer_s: float = 5.0
    """s, longest time a bogie's valve pair may stay out of fill without a break; then
    that bogie's WSP is inhibited until standstill. Source: WABCO's "standard" 5 s
    (docs/physics.md, "Safety timer"); see default.toml."""
    wheel_accel_max_mps2: float = 60.0
    """m/s^2, largest change of a wheelset's peripheral speed per second that is
    physically possible; a larger jump between two ticks marks the encoder faulty."""
    zero_speed_kmh: float = 1.8
    """km/h, a wheelset below this speed "reads zero"."""
    zero_time_s: float = 2.0
    """s, longest a wheelset may read zero while v_est is above the cut-off (longer than
    a slide under WSP can last); then the encoder is judged faulty."""
    no_recovery_time_s: float = 1.0
    """s, longest a wheelset of a bogie out of fill may show creep above the threshold
    while the bogie's other wheelset rolls (creep below a quarter of it); then its
    encoder is judged faulty (WHEEL_NO_RECOVERY)."""
    reference_rank: int = 2
    """1 or 2: v_max of eq (15) is the fastest (1, the paper) or the second fastest (2)
    wheelset measured this tick, so that one encoder reading fast (a wrong radius)
    cannot raise v_est on its own; see default.toml."""
    mode: str = "paper"
    """Which logic: "paper" (sec. 3 as published) or "adaptive" (firmware.adaptive)."""
    factor_band_pct: float = 3.0
    """%, learnable band of a wheelset's diameter factor around 1 (true radius over
    calibrated radius); docs/physics.md, "Wheels and their diameters"."""
    learn_speed_min_kmh: float = 20.0
    """km/h, no diameter learning below this v_est."""
    learn_accel_max_mps2: float = 0.1
    """m/s^2, no learning while the filtered vehicle acceleration exceeds this (either sign)."""
    learn_settle_s: float = 0.5
    """s, the learning conditions must have held this long before a factor moves."""
    learn_time_constant_s: float = 3.2
    """s, time constant of the factors' first-order learning (a power of two of ticks)."""
    learned_after_s: float = 10.0
    """s, of learning (or a valid load_factors) after which the factors count as learned."""
    a_min_mps2_adaptive: float = -1.2
    """m/s^2, deceleration bound of v_est in the adaptive logic (negative)."""
    a_min_modulating_mps2: float = -0.8
    """m/s^2, the same while any bogie modulates (the rail is then below the brake's
    demand, and so is the wagon's deceleration)."""
    a_full_application_mps2: float = 1.2
    """m/s^2, at least what the full application decelerates the wagon on dry rail: while
    v_est's bound is the modulating one, it is also at most a_unbraked_max_mps2 plus this
    times the mean pressure estimate over the full application."""
    a_unbraked_max_mps2: float = 0.2
    """m/s^2, at least what the wagon decelerates with no brake (running resistance and
    a climb)."""
    creep_target_init_pct: float = 4.0
    """%, the adaptive logic's starting creep target (it moves toward the adhesion peak)."""
    creep_target_min_pct: float = 1.5
    """%, lowest creep target."""
    creep_target_max_pct: float = 12.0
    """%, highest creep target."""
    target_rise_pct_per_s: float = 1.0
    """%/s, how fast the creep target climbs while the wheel holds stably near it."""
    learned_margin_pct: float = 0.5
    """%, creep margin added to the target once the factors are learned (the band is
    added before)."""
    slide_decel_mps2: float = 1.5
    """m/s^2, a wheel decelerating this much faster than v_est is sliding away: release."""
    reaccel_mps2: float = 1.0
    """m/s^2, a wheel re-accelerating this much faster than v_est is recovering: hold."""
    rail_back_accel_mps2: float = 1.0
    """m/s^2, a wheel of a modulating bogie that starts to spin up this much faster than
    v_est, long after the last release, marks the rail come back: quick steps."""
    reapply_hold_ticks: int = 2
    """ticks of hold between two one-tick fill steps on the way back to just below the
    pressure of the last runaway, and the shortest spacing of the slow steps above it."""
    reapply_hold_near_ticks: int = 16
    """ticks of hold before the first slow fill step after a runaway (the spacing then
    halves, down to reapply_hold_ticks, per step that causes no runaway); twice as many
    after each runaway that a step caused (step_runaway_ticks)."""
    step_runaway_ticks: int = 3
    """ticks: a runaway at most this many hold ticks after a fill step was caused by
    that step (the next first slow step then waits twice as long, up to the safety
    timer); a later one is the rail's (the spacing restarts at reapply_hold_near_ticks)."""
    reapply_gap_pct: float = 10.0
    """%, the quick re-application stops this far below the estimated cylinder pressure
    of the last runaway."""
    step_pulse_ms: int = 0
    """ms, how long a slow re-application step fills before the bogie holds for the
    rest of the tick (0: the whole tick); a multiple of ValveCommand PulseN's step."""
    quick_pulse_ms: int = 0
    """ms, the same for a quick re-application step."""
    break_pulse_ms: int = 0
    """ms, the same for the fill that ends a hold at its limit before the safety timer."""
    pulse_above_pct: float = 0.0
    """%, a re-application step is pulsed only where a whole fill tick would raise the
    cylinder pressure by more than this share of it (0: wherever its pulse is set)."""
    anticipate_release_ticks: int = 2
    """ticks of release of every other bogie still at the full application when one
    runs away from it: the rail that stopped one bogie's wheels lies ahead of the
    others (0: none)."""
    bogie_pitch_m: float = 15.3
    """m between neighbouring bogies' centres (the wagon's geometry): a bogie k away
    from the one that ran away reaches that rail after about k times this."""
    anticipate_follow_margin_m: float = 0.0
    """m a bogie released in anticipation travels past its pitch distance from the
    one that ran away before it steps its pressure up again."""
    cylinder_full_bar_g: float = 3.6
    """bar gauge, the cylinder pressure of a full application (the distributor's limit;
    paper sec. 2): the source of the core's cylinder-pressure model."""
    cylinder_volume_l: tuple[float, ...] = (16.0, 13.0, 16.0)
    """L, the air volume of each bogie's cylinders (docs/physics.md, "Cylinders")."""
    no_valve_conductance_dm3_s_bar: float = 10.0
    """dm^3/(s bar), ISO 6358 sonic conductance C of the NO (hold) valve, the fill
    path: it sets the pressure step of one fill tick (docs/physics.md, "Valve flow
    (ISO 6358)")."""
    nc_valve_conductance_dm3_s_bar: float = 10.0
    """dm^3/(s bar), ISO 6358 sonic conductance C of the NC (dump) valve, the vent
    path: it sets the pressure step of one release tick (same section)."""
    valve_critical_ratio: float = 0.3
    """ISO 6358 critical pressure ratio b of both WSP valves (same section)."""


# (section, key, kind, low, high, hint).  kind: "int", "float", "floats".
_FIELDS: tuple[tuple[str, str, str, float, float, str], ...] = (
    ("encoder", "pulses_per_rev", "int", 1, 1000, "an integer number of pulses per turn"),
    ("encoder", "wheel_radius_m", "floats", 0.1, 1.0, "six radii in metres, e.g. 0.46"),
    ("timing", "tick_period_s", "float", 0.01, 0.3, "the tick period in seconds, e.g. 0.1"),
    ("estimator", "a_min_mps2", "float", -10.0, -0.01, "a negative deceleration, e.g. -1.5"),
    ("estimator", "reference_rank", "int", 1, 2, "1 (fastest wheelset) or 2 (second fastest)"),
    ("logic", "cutoff_speed_kmh", "float", 0.0, 50.0, "a speed in km/h, e.g. 3.0"),
    ("logic", "band_lower_kmh", "floats", 0.0, 400.0, "increasing km/h edges starting at 0"),
    ("logic", "creep_threshold_pct", "floats", 0.01, 50.0, "percent creep per band, e.g. 1.0"),
    ("safety", "safety_timer_s", "float", 0.5, 20.0, "a time in seconds, e.g. 5.0"),
    ("safety", "wheel_accel_max_mps2", "float", 5.0, 1000.0, "an acceleration, e.g. 60.0"),
    ("safety", "zero_speed_kmh", "float", 0.1, 20.0, "a speed in km/h, e.g. 1.8"),
    ("safety", "zero_time_s", "float", 0.2, 20.0, "a time in seconds, e.g. 2.0"),
    ("safety", "no_recovery_time_s", "float", 0.2, 20.0, "a time in seconds, e.g. 1.0"),
)

# Optional fields: (section, key, kind, low, high, hint); absent means the dataclass
# default. ``logic.mode`` is absent from files older than the adaptive logic, which
# are the paper's; the ``[adaptive]`` keys are read in either mode (paper ignores them).
_OPTIONAL: tuple[tuple[str, str, str, float, float, str], ...] = (
    ("logic", "mode", "mode", 0, 0, 'one of "paper", "adaptive"'),
    ("adaptive", "factor_band_pct", "float", 0.1, 10.0, "a percentage, e.g. 3.0"),
    ("adaptive", "learn_speed_min_kmh", "float", 5.0, 200.0, "a speed in km/h, e.g. 20.0"),
    ("adaptive", "learn_accel_max_mps2", "float", 0.01, 1.0, "an acceleration, e.g. 0.1"),
    ("adaptive", "learn_settle_s", "float", 0.1, 60.0, "a time in seconds, e.g. 2.0"),
    ("adaptive", "learn_time_constant_s", "float", 0.2, 600.0, "a time in seconds, e.g. 3.2"),
    ("adaptive", "learned_after_s", "float", 0.1, 600.0, "a time in seconds, e.g. 10.0"),
    ("adaptive", "a_min_mps2", "float", -10.0, -0.01, "a negative deceleration, e.g. -1.2"),
    (
        "adaptive",
        "a_min_modulating_mps2",
        "float",
        -10.0,
        -0.01,
        "a negative deceleration, e.g. -0.8",
    ),
    ("adaptive", "a_full_application_mps2", "float", 0.1, 10.0, "an acceleration, e.g. 1.2"),
    ("adaptive", "a_unbraked_max_mps2", "float", 0.0, 5.0, "an acceleration, e.g. 0.2"),
    ("adaptive", "creep_target_init_pct", "float", 0.1, 30.0, "percent creep, e.g. 4.0"),
    ("adaptive", "creep_target_min_pct", "float", 0.1, 30.0, "percent creep, e.g. 1.5"),
    ("adaptive", "creep_target_max_pct", "float", 0.1, 30.0, "percent creep, e.g. 12.0"),
    ("adaptive", "target_rise_pct_per_s", "float", 0.0, 20.0, "percent per second, e.g. 1.0"),
    ("adaptive", "learned_margin_pct", "float", 0.0, 10.0, "percent creep, e.g. 0.5"),
    ("adaptive", "slide_decel_mps2", "float", 0.2, 50.0, "an acceleration, e.g. 3.0"),
    ("adaptive", "reaccel_mps2", "float", 0.1, 50.0, "an acceleration, e.g. 1.0"),
    ("adaptive", "rail_back_accel_mps2", "float", 0.1, 50.0, "an acceleration, e.g. 1.0"),
    ("adaptive", "reapply_hold_ticks", "int", 0, 20, "a whole number of ticks, e.g. 3"),
    ("adaptive", "reapply_hold_near_ticks", "int", 0, 40, "a whole number of ticks, e.g. 8"),
    ("adaptive", "step_runaway_ticks", "int", 0, 20, "a whole number of ticks, e.g. 2"),
    ("adaptive", "reapply_gap_pct", "float", 0.0, 50.0, "a percentage, e.g. 10.0"),
    ("adaptive", "anticipate_release_ticks", "int", 0, 10, "a whole number of ticks, e.g. 2"),
    ("adaptive", "bogie_pitch_m", "float", 1.0, 100.0, "a distance in m, e.g. 15.3"),
    ("adaptive", "anticipate_follow_margin_m", "float", 0.0, 100.0, "a distance in m, e.g. 3.0"),
    ("adaptive", "step_pulse_ms", "int", 0, 250, "a pulse in ms, e.g. 30 (0: a whole tick)"),
    ("adaptive", "quick_pulse_ms", "int", 0, 250, "a pulse in ms, e.g. 30 (0: a whole tick)"),
    ("adaptive", "break_pulse_ms", "int", 0, 250, "a pulse in ms, e.g. 30 (0: a whole tick)"),
    ("adaptive", "pulse_above_pct", "float", 0.0, 100.0, "a percentage, e.g. 10.0"),
    ("adaptive", "cylinder_full_bar_g", "float", 0.5, 10.0, "a gauge pressure in bar, e.g. 3.6"),
    ("adaptive", "cylinder_volume_l", "floats", 1.0, 100.0, "three volumes in litres, e.g. 16.0"),
    ("adaptive", "no_valve_conductance_dm3_s_bar", "float", 0.5, 100.0, "dm^3/(s bar), e.g. 10.0"),
    ("adaptive", "nc_valve_conductance_dm3_s_bar", "float", 0.5, 100.0, "dm^3/(s bar), e.g. 10.0"),
    ("adaptive", "valve_critical_ratio", "float", 0.05, 0.9, "a pressure ratio, e.g. 0.3"),
)
_ATTR = {("adaptive", "a_min_mps2"): "a_min_mps2_adaptive"}
"""Dataclass attribute of a file key where the two differ."""
ADAPTIVE_FIELDS = tuple(_ATTR.get((s, k), k) for s, k, *_ in _OPTIONAL if s == "adaptive")
"""The Calibration fields of the ``[adaptive]`` section (the paper's logic reads none)."""


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _check_value(src: str, name: str, kind: str, v: Any, lo: float, hi: float, hint: str) -> Any:
    def bad(problem: str) -> CalibrationError:
        return CalibrationError(src, name, problem, f"write {hint} (allowed {lo} .. {hi})")

    if kind == "int":
        if not isinstance(v, int) or isinstance(v, bool):
            raise bad(f"expected an integer, got {type(v).__name__} {v!r}")
        if not lo <= v <= hi:
            raise bad(f"{v} is out of range")
        return v
    if kind == "mode":
        if v not in MODES:
            raise CalibrationError(src, name, f"{v!r} is not a logic", f"write {hint}")
        return v
    if kind == "float":
        if not _number(v):
            raise bad(f"expected a number, got {type(v).__name__} {v!r}")
        x = float(v)
        if not math.isfinite(x) or not lo <= x <= hi:
            raise bad(f"{v} is out of range")
        return x
    if not isinstance(v, list) or not v:
        raise bad(f"expected a non-empty array of numbers, got {type(v).__name__} {v!r}")
    out = []
    for i, item in enumerate(v):
        if not _number(item):
            raise bad(f"element {i} is {type(item).__name__} {item!r}, not a number")
        x = float(item)
        if not math.isfinite(x) or not lo <= x <= hi:
            raise bad(f"element {i} = {item} is out of range")
        out.append(x)
    return tuple(out)


def calibration_from_mapping(data: dict[str, Any], source: str = "<mapping>") -> Calibration:
    """Build and validate a Calibration from parsed TOML (sections of key/values)."""
    known: dict[str, set[str]] = {}
    for section, key, _, _, _, _ in _FIELDS + _OPTIONAL:
        known.setdefault(section, set()).add(key)
    for section, body in data.items():
        if section not in known:
            raise CalibrationError(
                source, section, "unknown section", f"use only {sorted(known)} (check spelling)"
            )
        if not isinstance(body, dict):
            raise CalibrationError(
                source, section, "is not a table", f"write it as a [{section}] table"
            )
        for key in body:
            if key not in known[section]:
                raise CalibrationError(
                    source,
                    f"{section}.{key}",
                    "unknown field",
                    f"use only {sorted(known[section])} in [{section}] (check spelling)",
                )
    values: dict[str, Any] = {}
    for section, key, kind, lo, hi, hint in _FIELDS:
        name = f"{section}.{key}"
        body = data.get(section)
        if not isinstance(body, dict) or key not in body:
            raise CalibrationError(
                source, name, "is missing", f"add '{key} = ...' under [{section}] ({hint})"
            )
        values[key] = _check_value(source, name, kind, body[key], lo, hi, hint)
    optional: dict[str, Any] = {}
    for section, key, kind, lo, hi, hint in _OPTIONAL:
        body = data.get(section)
        if isinstance(body, dict) and key in body:
            name = f"{section}.{key}"
            attr = _ATTR.get((section, key), key)
            optional[attr] = _check_value(source, name, kind, body[key], lo, hi, hint)

    radii = values["wheel_radius_m"]
    if len(radii) != N_WHEELSETS:
        raise CalibrationError(
            source,
            "encoder.wheel_radius_m",
            f"has {len(radii)} radii",
            f"give exactly {N_WHEELSETS}, one per wheelset 1..6",
        )
    bands = values["band_lower_kmh"]
    thresholds = values["creep_threshold_pct"]
    if bands[0] != 0.0:
        raise CalibrationError(
            source, "logic.band_lower_kmh", f"starts at {bands[0]}", "make the first edge 0.0"
        )
    for i in range(1, len(bands)):
        if bands[i] <= bands[i - 1]:
            raise CalibrationError(
                source,
                "logic.band_lower_kmh",
                f"edge {i} ({bands[i]}) is not above edge {i - 1} ({bands[i - 1]})",
                "list the band edges in strictly increasing order",
            )
    if len(bands) > MAX_BANDS:
        raise CalibrationError(
            source, "logic.band_lower_kmh", f"has {len(bands)} bands", f"use at most {MAX_BANDS}"
        )
    if len(thresholds) != len(bands):
        raise CalibrationError(
            source,
            "logic.creep_threshold_pct",
            f"has {len(thresholds)} values for {len(bands)} bands",
            "give one threshold per entry of band_lower_kmh",
        )
    cal = Calibration(
        pulses_per_rev=values["pulses_per_rev"],
        wheel_radius_m=radii,
        tick_period_s=values["tick_period_s"],
        a_min_mps2=values["a_min_mps2"],
        cutoff_speed_kmh=values["cutoff_speed_kmh"],
        band_lower_kmh=bands,
        creep_threshold_pct=thresholds,
        safety_timer_s=values["safety_timer_s"],
        wheel_accel_max_mps2=values["wheel_accel_max_mps2"],
        zero_speed_kmh=values["zero_speed_kmh"],
        zero_time_s=values["zero_time_s"],
        no_recovery_time_s=values["no_recovery_time_s"],
        reference_rank=values["reference_rank"],
        **optional,
    )
    _check_adaptive(cal, source)
    return cal


def _check_adaptive(cal: Calibration, source: str) -> None:
    """Consistency of the [adaptive] fields (whatever the mode: a sweep may switch it)."""
    if not cal.creep_target_min_pct <= cal.creep_target_init_pct <= cal.creep_target_max_pct:
        raise CalibrationError(
            source,
            "adaptive.creep_target_init_pct",
            f"{cal.creep_target_init_pct} is not within creep_target_min_pct "
            f"{cal.creep_target_min_pct} .. creep_target_max_pct {cal.creep_target_max_pct}",
            "order them min <= init <= max",
        )
    step, top = pulse_step_ms(), pulse_max_ms()
    tick_ms = cal.tick_period_s * 1000.0
    for key in ("step_pulse_ms", "quick_pulse_ms", "break_pulse_ms"):
        ms = getattr(cal, key)
        if ms % step != 0 or ms > top or (ms > 0 and ms >= tick_ms):
            raise CalibrationError(
                source,
                f"adaptive.{key}",
                f"{ms} ms is not a pulse ValveCommand carries in a {tick_ms:g} ms tick",
                f"write 0 (the whole tick) or a multiple of {step} up to "
                f"{min(top, int(math.ceil(tick_ms)) - step)} ms (can_dbc PulseN)",
            )
    if len(cal.cylinder_volume_l) != N_BOGIES:
        raise CalibrationError(
            source,
            "adaptive.cylinder_volume_l",
            f"has {len(cal.cylinder_volume_l)} volumes",
            f"give exactly {N_BOGIES}, one per bogie 1..3",
        )


def load_calibration(path: str | Path | None = None) -> Calibration:
    """Read and validate a calibration TOML file (default: firmware/calibration/default.toml).

    Raises CalibrationError (never OSError or a TOML parser error) if the file cannot be
    read, is not valid TOML, or any field is missing, unknown, mistyped or out of range.
    """
    p = DEFAULT_PATH if path is None else Path(path)
    src = str(p)
    try:
        text = p.read_bytes().decode("utf-8")
    except OSError as exc:
        raise CalibrationError(
            src, "", f"cannot be read ({exc.strerror or exc})", "check the path and permissions"
        ) from None
    except UnicodeDecodeError:
        raise CalibrationError(src, "", "is not UTF-8 text", "save it as UTF-8") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(
            src, "", f"is not valid TOML ({exc})", "correct the syntax at that line"
        ) from None
    return calibration_from_mapping(data, src)


if __name__ == "__main__":
    # `python -m firmware.calibration [--calibration F] [--emit-c FILE]` (firmware.calibration_c)
    from firmware.calibration_c import main

    raise SystemExit(main())

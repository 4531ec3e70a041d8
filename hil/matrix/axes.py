"""The axes of a matrix, their value grammar and canonical spelling.

Each axis value is checked and written in one canonical form: the case id is a hash
of the canonical values, and results.csv holds them as they are, so a value read
back from the CSV parses to the same case.

Axes (TOML key: values):

- `speed_kmh`: initial speed, (0, 160] km/h.
- `load`: "empty", "loaded", or a payload fraction 0..1 (0 = empty, 1 = loaded; in
  between, plant_sim.params.params_at_payload interpolates the two sets).
- `adhesion`: the rail along the track, measured from the leading wheelset at t = 0:
  `dry`, `degraded` (uniform); `drop@X` (dry, degraded from X m); `recovery@X`
  (degraded, dry from X m); `patch@X+L` (dry with a degraded patch from X m, L m
  long); `alternating@D+L` (D m dry, L m degraded, repeated over the distance
  the run would coast and then stop in at ALTERNATING_DECEL_MPS2, dry after).
  Any of them may end in `*S`: every Polach mu0 times S (e.g. `degraded*0.5` is
  below Table 1's degraded set, `dry*0.5` between its two sets).
- `radius_spread_pct`: each wheelset's true radius is the nominal one times
  (1 + u), u drawn uniformly in +-spread % per wheelset from the case's own seed;
  the controller's calibration keeps the nominal radius. 0..5 %.
- `radius_draw`: which draw (an integer >= 0): several draws of one spread.
- `brake`: `emergency`, `full_service`, optionally with the distributor regime
  `:P` or `:G` (default P), e.g. `full_service:G`.
- `brake_start_s`: time the wagon coasts before the brake command, 0..120 s
  (0: at power-up).
- `valve_latency_s`: controller command to valve, 0..1 s, a whole number of
  plant time steps.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import NamedTuple

from plant_sim.scenario import RunSettings

ALTERNATING_DECEL_MPS2 = 0.1  # below any stop that sees dry rail half the time
MIN_STRETCH_M = 5.0
ADHESION_KINDS = ("dry", "degraded", "drop", "recovery", "patch", "alternating")
BRAKES = ("emergency", "full_service")
REGIMES = ("P", "G")


def fmt_number(x: float) -> str:
    """Shortest exact spelling of a float, without a trailing '.0' (100, 0.5, 1e-05)."""
    s = repr(float(x))
    return s[:-2] if s.endswith(".0") else s


def _number(value: object, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise ValueError(f"{what}: expected a number, got {type(value).__name__} {value!r}")
    try:
        x = float(value)
    except ValueError:
        raise ValueError(f"{what}: expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{what}: expected a finite number, got {value!r}")
    return x


def _in_range(value: object, what: str, lo: float, hi: float, lo_open: bool = False) -> str:
    x = _number(value, what)
    if x < lo or x > hi or (lo_open and x == lo):
        bracket = "(" if lo_open else "["
        raise ValueError(f"{what}: {value!r} outside {bracket}{fmt_number(lo)}, {fmt_number(hi)}]")
    return fmt_number(x)


def canon_speed(value: object) -> str:
    return _in_range(value, "speed_kmh", 0.0, 160.0, lo_open=True)


def canon_load(value: object) -> str:
    if value in ("empty", "loaded"):
        return str(value)
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise ValueError(
                f"load: {value!r} unknown; use 'empty', 'loaded' or a payload fraction 0..1"
            ) from None
    x = float(_in_range(value, "load", 0.0, 1.0))
    return "empty" if x == 0.0 else "loaded" if x == 1.0 else fmt_number(x)


def payload_fraction(load: str) -> float:
    """0 for 'empty', 1 for 'loaded', else the fraction a canonical load spells."""
    return 0.0 if load == "empty" else 1.0 if load == "loaded" else float(load)


class AdhesionPattern(NamedTuple):
    """One value of the adhesion axis, parsed: lengths in m, scale on mu0."""

    kind: str
    at_m: float = 0.0
    length_m: float = 0.0
    mu0_scale: float = 1.0

    def canonical(self) -> str:
        if self.kind in ("dry", "degraded"):
            text = self.kind
        elif self.kind in ("drop", "recovery"):
            text = f"{self.kind}@{fmt_number(self.at_m)}"
        else:
            text = f"{self.kind}@{fmt_number(self.at_m)}+{fmt_number(self.length_m)}"
        return text if self.mu0_scale == 1.0 else f"{text}*{fmt_number(self.mu0_scale)}"


_ADHESION_RE = re.compile(
    r"^(?P<kind>[a-z]+)(?:@(?P<a>[^+*]+)(?:\+(?P<b>[^*]+))?)?(?:\*(?P<s>.+))?$"
)
_ADHESION_HELP = (
    "use dry, degraded, drop@X, recovery@X, patch@X+L or alternating@D+L (metres), "
    "optionally followed by *S to scale mu0, e.g. 'patch@150+50*0.8'"
)


def parse_adhesion(value: object) -> AdhesionPattern:
    if not isinstance(value, str):
        raise ValueError(f"adhesion: expected a string, got {type(value).__name__} {value!r}")
    m = _ADHESION_RE.match(value.strip())
    if m is None or m["kind"] not in ADHESION_KINDS:
        raise ValueError(f"adhesion: {value!r} not understood; {_ADHESION_HELP}")
    kind, a, b, s = m["kind"], m["a"], m["b"], m["s"]
    needs = {"dry": 0, "degraded": 0, "drop": 1, "recovery": 1, "patch": 2, "alternating": 2}
    given = 0 if a is None else 1 if b is None else 2
    if given != needs[kind]:
        raise ValueError(f"adhesion: {value!r} needs {needs[kind]} length(s); {_ADHESION_HELP}")
    scale = 1.0 if s is None else float(_in_range(s, f"adhesion {value!r}: *S", 0.05, 2.0))
    at = 0.0 if a is None else float(_in_range(a, f"adhesion {value!r}: X", 0.0, 1e5))
    length = 0.0 if b is None else float(_in_range(b, f"adhesion {value!r}: L", 0.0, 1e5))
    if kind == "alternating" and min(at, length) < MIN_STRETCH_M:
        raise ValueError(
            f"adhesion: {value!r}: alternating lengths must be >= {fmt_number(MIN_STRETCH_M)} m"
        )
    if kind == "patch" and length < MIN_STRETCH_M:
        raise ValueError(f"adhesion: {value!r}: a patch must be >= {fmt_number(MIN_STRETCH_M)} m")
    return AdhesionPattern(kind, at, length, scale)


def canon_adhesion(value: object) -> str:
    return parse_adhesion(value).canonical()


class BrakeChoice(NamedTuple):
    command: str
    regime: str


def parse_brake(value: object) -> BrakeChoice:
    text = value if isinstance(value, str) else ""
    command, _, regime = text.partition(":")
    regime = regime or "P"
    if command not in BRAKES or regime not in REGIMES:
        raise ValueError(
            f"brake: {value!r} unknown; use emergency or full_service, optionally with "
            f":P or :G (e.g. 'full_service:G')"
        )
    return BrakeChoice(command, regime)


def canon_brake(value: object) -> str:
    b = parse_brake(value)
    return f"{b.command}:{b.regime}"


def canon_spread(value: object) -> str:
    return _in_range(value, "radius_spread_pct", 0.0, 5.0)


def canon_draw(value: object) -> str:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"radius_draw: expected an integer >= 0, got {value!r}")
    return str(value)


def canon_start(value: object) -> str:
    return _in_range(value, "brake_start_s", 0.0, 120.0)


def canon_latency(value: object) -> str:
    text = _in_range(value, "valve_latency_s", 0.0, 1.0)
    step = RunSettings().time_step_s
    n = float(text) / step
    if abs(n - round(n)) > 1e-6:
        raise ValueError(
            f"valve_latency_s: {value!r} is not a whole number of plant time steps "
            f"({fmt_number(step)} s)"
        )
    return text


class Axis(NamedTuple):
    name: str
    canon: Callable[[object], str]
    default: str


AXES: tuple[Axis, ...] = (
    Axis("speed_kmh", canon_speed, "100"),
    Axis("load", canon_load, "loaded"),
    Axis("adhesion", canon_adhesion, "degraded"),
    Axis("radius_spread_pct", canon_spread, "0"),
    Axis("radius_draw", canon_draw, "0"),
    Axis("brake", canon_brake, "emergency:P"),
    Axis("brake_start_s", canon_start, "1"),
    Axis("valve_latency_s", canon_latency, "0.01"),
)
AXIS_NAMES: tuple[str, ...] = tuple(a.name for a in AXES)

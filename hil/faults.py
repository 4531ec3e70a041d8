"""Fault specs for `wsp hil --fault SPEC`: grammar, parsing, and who injects what.

Grammar (one fault, or several joined by ``+``)::

    SPEC  := FAULT ("+" FAULT)*
    FAULT := KIND [":" KEY "=" VALUE ("," KEY "=" VALUE)*]

Times are plant (simulated) seconds from the start of the run (the brake command is
at the scenario's ``brake.start_s``, 1 s in the paper's scenarios); the gateway reads
the time from the Sync frames it forwards.  "E2E frames" are the encoder readings
(plant -> firmware) and ValveCommand (firmware -> plant); ``dir`` picks the direction:
``both`` (default), ``fw`` (towards the firmware only) or ``plant`` (towards the plant).

Kinds, their keys (default) and who injects them:

- ``loss:p=P[,at=S,len=L,dir=D]``  each E2E frame dropped with probability P (gateway)
- ``burst:start=S,len=L[,every=E,dir=D]``  every E2E frame dropped for L s from S,
  repeated every E s if given (gateway)
- ``delay:ms=M[,dir=D]``  every frame (Sync too, order kept) held M ms (gateway); in
  lockstep this only costs wall time, in realtime it is latency
- ``dup:p=P[,dir=D]``  each E2E frame sent twice with probability P (gateway)
- ``crc:p=P[,dir=D]``  each E2E frame's CRC byte corrupted with probability P (gateway)
- ``silence:at=S,len=L``  nothing crosses either way for L s but the Sync, which stands
  for the board's own tick timer (a bus goes silent, the board's timer does not): the
  board ticks without readings, the valve drivers get no commands (gateway)
- ``flood:rate=R[,at=S,len=L]``  R random and malformed frames per wall-clock second
  (the window at/len is in plant time) on the firmware's bus: wrong DLC, unknown ids,
  extended ids, remote and error frames, bad CRC on encoder ids, random ids and data
  (gateway)
- ``stuck:wheel=N,at=S``  encoder N's latch freezes: same count, edge and sample time,
  with a fresh E2E counter and CRC (plant)
- ``dead:wheel=N,at=S``  encoder N gives no more pulses: count and edge time frozen,
  sample time runs (plant)
- ``radius:wheel=N,scale=X[,at=S]``  encoder N counts X times the true angle, i.e. reads
  X times the speed, as with a wrongly calibrated wheel diameter (plant)
- ``kill:at=S[,restart=R]``  the firmware process is SIGKILLed at S and started again R s
  later (hil_run)

A bad spec raises FaultSpecError (a ValueError: `wsp` prints it as one `error:` line)
naming the fault, the key and what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

GATEWAY_KINDS = ("loss", "burst", "delay", "dup", "crc", "silence", "flood")
PLANT_KINDS = ("stuck", "dead", "radius")
RUNNER_KINDS = ("kill",)

# kind -> {key: (required, low, high, integer)}
_KEYS: dict[str, dict[str, tuple[bool, float, float, bool]]] = {
    "loss": {"p": (True, 0.0, 1.0, False), "at": (False, 0.0, 1e5, False),
             "len": (False, 0.0, 1e5, False)},
    "burst": {"start": (True, 0.0, 1e5, False), "len": (True, 0.0, 1e5, False),
              "every": (False, 0.01, 1e5, False)},
    "delay": {"ms": (True, 0.0, 10_000.0, False)},
    "dup": {"p": (True, 0.0, 1.0, False)},
    "crc": {"p": (True, 0.0, 1.0, False)},
    "silence": {"at": (True, 0.0, 1e5, False), "len": (True, 0.0, 1e5, False)},
    "flood": {"rate": (True, 1.0, 100_000.0, False), "at": (False, 0.0, 1e5, False),
              "len": (False, 0.0, 1e5, False)},
    "stuck": {"wheel": (True, 1, 6, True), "at": (True, 0.0, 1e5, False)},
    "dead": {"wheel": (True, 1, 6, True), "at": (True, 0.0, 1e5, False)},
    "radius": {"wheel": (True, 1, 6, True), "scale": (True, 0.5, 2.0, False),
               "at": (False, 0.0, 1e5, False)},
    "kill": {"at": (True, 0.0, 1e5, False), "restart": (False, 0.0, 1e5, False)},
}  # fmt: skip
_DIR_KINDS = ("loss", "burst", "delay", "dup", "crc")
DIRECTIONS = ("both", "fw", "plant")


class FaultSpecError(ValueError):
    """A --fault SPEC that cannot be used."""


@dataclass(frozen=True)
class Fault:
    kind: str
    params: dict[str, float] = field(default_factory=dict)
    direction: str = "both"
    text: str = ""

    def get(self, key: str, default: float = math.nan) -> float:
        return self.params.get(key, default)

    @property
    def onset_s(self) -> float | None:
        """Plant time the fault starts (None: from the start / not timed)."""
        for key in ("at", "start"):
            if key in self.params:
                return self.params[key]
        return None

    @property
    def wheel(self) -> int | None:
        """0-based wheelset index of an encoder fault."""
        return int(self.params["wheel"]) - 1 if "wheel" in self.params else None

    def active(self, t: float) -> bool:
        """Whether a timed window fault (burst, silence, loss/flood with at/len) is on at t."""
        if self.kind == "burst":
            start, length = self.params["start"], self.params["len"]
            if t < start:
                return False
            every = self.params.get("every")
            dt = (t - start) % every if every else t - start
            return dt < length
        at = self.params.get("at", 0.0)
        length = self.params.get("len", math.inf)
        return at <= t < at + length


@dataclass(frozen=True)
class FaultSet:
    faults: tuple[Fault, ...]
    text: str

    def of(self, kinds: tuple[str, ...]) -> list[Fault]:
        return [f for f in self.faults if f.kind in kinds]

    @property
    def gateway(self) -> list[Fault]:
        return self.of(GATEWAY_KINDS)

    @property
    def plant(self) -> list[Fault]:
        return self.of(PLANT_KINDS)

    @property
    def kill(self) -> Fault | None:
        k = self.of(RUNNER_KINDS)
        return k[0] if k else None


def _number(kind: str, key: str, raw: str) -> float:
    try:
        x = float(raw)
    except ValueError:
        raise FaultSpecError(f"fault '{kind}': {key}={raw!r} is not a number") from None
    if not math.isfinite(x):
        raise FaultSpecError(f"fault '{kind}': {key}={raw!r} must be finite")
    return x


def parse_fault(text: str) -> Fault:
    """One FAULT (see the module doc)."""
    text = text.strip()
    if not text:
        raise FaultSpecError("empty fault spec; e.g. loss:p=0.2 (see `wsp hil --help`)")
    kind, _, rest = text.partition(":")
    kind = kind.strip().lower()
    if kind not in _KEYS:
        raise FaultSpecError(f"unknown fault kind {kind!r}; use one of {', '.join(_KEYS)}")
    allowed = _KEYS[kind]
    params: dict[str, float] = {}
    direction = "both"
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, raw = item.partition("=")
        key = key.strip().lower()
        if not eq:
            raise FaultSpecError(f"fault '{kind}': {item!r} is not key=value")
        if key == "dir" and kind in _DIR_KINDS:
            if raw.strip() not in DIRECTIONS:
                raise FaultSpecError(f"fault '{kind}': dir must be one of {DIRECTIONS}")
            direction = raw.strip()
            continue
        if key not in allowed:
            keys = list(allowed) + (["dir"] if kind in _DIR_KINDS else [])
            raise FaultSpecError(f"fault '{kind}': unknown key {key!r}; allowed: {keys}")
        if key in params:
            raise FaultSpecError(f"fault '{kind}': {key} given twice")
        _, lo, hi, integer = allowed[key]
        x = _number(kind, key, raw.strip())
        if integer and x != int(x):
            raise FaultSpecError(f"fault '{kind}': {key} must be an integer, got {raw}")
        if not lo <= x <= hi:
            raise FaultSpecError(f"fault '{kind}': {key}={raw} out of range {lo:g}..{hi:g}")
        params[key] = x
    missing = [k for k, (req, *_) in allowed.items() if req and k not in params]
    if missing:
        example = ",".join(f"{k}=..." for k, (req, *_) in allowed.items() if req)
        raise FaultSpecError(
            f"fault '{kind}': missing {', '.join(missing)} (write {kind}:{example})"
        )
    return Fault(kind, params, direction, text)


def parse_spec(spec: str) -> FaultSet:
    """A whole SPEC: faults joined by '+'.  At most one kill and one fault per encoder."""
    faults = tuple(parse_fault(part) for part in spec.split("+"))
    if len([f for f in faults if f.kind == "kill"]) > 1:
        raise FaultSpecError("at most one kill fault per run")
    wheels = [f.wheel for f in faults if f.kind in PLANT_KINDS]
    if len(wheels) != len(set(wheels)):
        raise FaultSpecError("at most one encoder fault (stuck/dead/radius) per wheel")
    return FaultSet(faults, spec)


def plant_args(fs: FaultSet) -> list[str]:
    """The plant process's arguments for the encoder-level faults."""
    out: list[str] = []
    for f in fs.plant:
        out += ["--encoder-fault", f.text]
    return out

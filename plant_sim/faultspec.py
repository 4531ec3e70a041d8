"""The fault SPEC grammar and its parser, shared by every layer that injects faults.

Grammar (one fault, or several joined by ``+``)::

    SPEC  := FAULT ("+" FAULT)*
    FAULT := KIND [":" KEY "=" VALUE ("," KEY "=" VALUE)*]

Every VALUE is a finite number, except ``dir`` (``both``, ``fw`` or ``plant``), which
only the kinds a layer declares as directional take. Each layer declares its own kinds
and their keys (a `Kinds` table) and parses with it: the plant's encoder faults are
`ENCODER_KINDS` here; the HIL runner adds the gateway's and its own (hil/faults.py),
where the kinds are described. A bad FAULT raises FaultSpecError (a ValueError)
naming the fault, the key and what is allowed, in one line.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

DIRECTIONS = ("both", "fw", "plant")


class FaultSpecError(ValueError):
    """A fault SPEC that cannot be used."""


class Key(NamedTuple):
    """One key of a fault kind: whether it must be given, its range, integer or not."""

    required: bool
    low: float
    high: float
    integer: bool = False


Kinds = Mapping[str, Mapping[str, Key]]  # kind -> key -> Key

WHEEL = Key(True, 1, 6, integer=True)  # encoders are numbered 1..6, as on the bus
ENCODER_KINDS: dict[str, dict[str, Key]] = {
    "stuck": {"wheel": WHEEL, "at": Key(True, 0.0, 1e5)},
    "dead": {"wheel": WHEEL, "at": Key(True, 0.0, 1e5)},
    "radius": {"wheel": WHEEL, "scale": Key(True, 0.5, 2.0), "at": Key(False, 0.0, 1e5)},
}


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


def _number(kind: str, key: str, raw: str) -> float:
    try:
        x = float(raw)
    except ValueError:
        raise FaultSpecError(f"fault '{kind}': {key}={raw!r} is not a number") from None
    if not math.isfinite(x):
        raise FaultSpecError(f"fault '{kind}': {key}={raw!r} must be finite")
    return x


def parse_fault(text: str, kinds: Kinds, directional: Collection[str] = ()) -> Fault:
    """One FAULT of one of `kinds`; the kinds in `directional` also take ``dir``."""
    text = text.strip()
    if not text:
        raise FaultSpecError(
            f"empty fault spec; write KIND:KEY=VALUE,... with KIND one of {', '.join(kinds)}"
        )
    kind, _, rest = text.partition(":")
    kind = kind.strip().lower()
    if kind not in kinds:
        raise FaultSpecError(f"unknown fault kind {kind!r}; use one of {', '.join(kinds)}")
    allowed = kinds[kind]
    params: dict[str, float] = {}
    direction = "both"
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, raw = item.partition("=")
        key = key.strip().lower()
        if not eq:
            raise FaultSpecError(f"fault '{kind}': {item!r} is not key=value")
        if key == "dir" and kind in directional:
            if raw.strip() not in DIRECTIONS:
                raise FaultSpecError(f"fault '{kind}': dir must be one of {DIRECTIONS}")
            direction = raw.strip()
            continue
        if key not in allowed:
            keys = list(allowed) + (["dir"] if kind in directional else [])
            raise FaultSpecError(f"fault '{kind}': unknown key {key!r}; allowed: {keys}")
        if key in params:
            raise FaultSpecError(f"fault '{kind}': {key} given twice")
        spec = allowed[key]
        x = _number(kind, key, raw.strip())
        if spec.integer and x != int(x):
            raise FaultSpecError(f"fault '{kind}': {key} must be an integer, got {raw}")
        if not spec.low <= x <= spec.high:
            raise FaultSpecError(
                f"fault '{kind}': {key}={raw} out of range; "
                f"{key} must be {spec.low:g}..{spec.high:g}"
            )
        params[key] = x
    missing = [k for k, spec in allowed.items() if spec.required and k not in params]
    if missing:
        example = ",".join(f"{k}=..." for k, spec in allowed.items() if spec.required)
        raise FaultSpecError(
            f"fault '{kind}': missing {', '.join(missing)} (write {kind}:{example})"
        )
    return Fault(kind, params, direction, text)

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

The grammar's parser, the Fault record and the encoder kinds' keys are
plant_sim.faultspec's (the plant process parses its own ``--encoder-fault``); the
gateway's and the runner's kinds and keys are declared here. A bad spec raises
FaultSpecError (a ValueError: `wsp` prints it as one `error:` line) naming the fault,
the key and what is allowed.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

from plant_sim.faultspec import ENCODER_KINDS, Fault, FaultSpecError, Key
from plant_sim.faultspec import parse_fault as _parse_fault

__all__ = ["Fault", "FaultSet", "FaultSpecError", "parse_fault", "parse_spec", "plant_args"]

_TIME = Key(False, 0.0, 1e5)  # an optional time or duration [s]
_P = Key(True, 0.0, 1.0)  # a probability

GATEWAY_KINDS: dict[str, dict[str, Key]] = {
    "loss": {"p": _P, "at": _TIME, "len": _TIME},
    "burst": {"start": Key(True, 0.0, 1e5), "len": Key(True, 0.0, 1e5),
              "every": Key(False, 0.01, 1e5)},
    "delay": {"ms": Key(True, 0.0, 10_000.0)},
    "dup": {"p": _P},
    "crc": {"p": _P},
    "silence": {"at": Key(True, 0.0, 1e5), "len": Key(True, 0.0, 1e5)},
    "flood": {"rate": Key(True, 1.0, 100_000.0), "at": _TIME, "len": _TIME},
}  # fmt: skip
RUNNER_KINDS: dict[str, dict[str, Key]] = {
    "kill": {"at": Key(True, 0.0, 1e5), "restart": _TIME},
}
KINDS = {**GATEWAY_KINDS, **ENCODER_KINDS, **RUNNER_KINDS}
DIR_KINDS = ("loss", "burst", "delay", "dup", "crc")  # kinds that take dir=both|fw|plant


@dataclass(frozen=True)
class FaultSet:
    faults: tuple[Fault, ...]
    text: str

    def of(self, kinds: Collection[str]) -> list[Fault]:
        return [f for f in self.faults if f.kind in kinds]

    @property
    def gateway(self) -> list[Fault]:
        return self.of(GATEWAY_KINDS)

    @property
    def plant(self) -> list[Fault]:
        return self.of(ENCODER_KINDS)

    @property
    def kill(self) -> Fault | None:
        k = self.of(RUNNER_KINDS)
        return k[0] if k else None


def parse_fault(text: str) -> Fault:
    """One FAULT of any kind (see the module doc)."""
    return _parse_fault(text, KINDS, DIR_KINDS)


def parse_spec(spec: str) -> FaultSet:
    """A whole SPEC: faults joined by '+'.  At most one kill and one fault per encoder."""
    faults = tuple(parse_fault(part) for part in spec.split("+"))
    if len([f for f in faults if f.kind == "kill"]) > 1:
        raise FaultSpecError("at most one kill fault per run")
    wheels = [f.wheel for f in faults if f.kind in ENCODER_KINDS]
    if len(wheels) != len(set(wheels)):
        raise FaultSpecError("at most one encoder fault (stuck/dead/radius) per wheel")
    return FaultSet(faults, spec)


def plant_args(fs: FaultSet) -> list[str]:
    """The plant process's arguments for the encoder-level faults."""
    out: list[str] = []
    for f in fs.plant:
        out += ["--encoder-fault", f.text]
    return out

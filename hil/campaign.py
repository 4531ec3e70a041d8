"""The fault campaign behind `wsp faults`: every single fault of the matrix, one HIL run
each (`wsp hil --fault`), judged against the safety criteria, as Markdown + JSON.

Every run uses one controller (``CONTROLLER``, the default logic, or ``paper``). For
each run, from what the run recorded: the fault's onset and the first reaction to
it, both read from the two recorded buses (`hil.fault_evidence`), whether the safe
state was reached, the stopping distance against the WSP `off` and the fault-free
runs of the same controller on the same scenario (in-process `wsp sim`, which
lockstep HIL reproduces exactly), the longest uninterrupted time any valve pair spent
out of fill (applied valves, as the plant counts them at its integration step and
reports them in PlantTruthValves), and whether the
processes stayed up. Each run starts with the firmware's NVM missing (its own run
folder): factors of 1, the unlearned case, as a board braking right after power-up.

Criteria (a run passes when all hold; ``CRITERIA`` says what each rests on):
- distance: stopping distance <= 1.05 x the distance with the WSP off;
- safety_timer: no valve pair out of fill longer than the safety timer + one tick (the
  plant holds the last valid command until the next one or its fallback, so a lost
  command that would have filled stretches the hold by a tick);
- detection: a reaction within 2 ticks of the onset, where the fault is visible on the
  bus (a delay in lockstep and a wrong wheel radius are not: the table says so);
- processes: firmware (or its restart), plant and gateway ended with status 0;
- safe_state: the wagon stopped with every valve pair in fill.
"""

from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from can_dbc import SYNC_PERIOD_S as TICK_S
from can_dbc import Codec
from firmware.calibration import calibration_path, load_calibration
from hil import fault_evidence as fe
from hil.faults import Fault, parse_spec

DEGRADED_SCENARIOS = (
    "paper-degraded-loaded",
    "degraded-empty",
    "degraded-loaded-120",
    "adhesion-drop-loaded",
    "service-degraded-loaded-g",
)
FULL_FAULTS = (
    "loss:p=0.2",
    "burst:start=3,len=0.5",
    "delay:ms=30",
    "dup:p=0.1",
    "crc:p=0.1",
    "stuck:wheel=2,at=3",
    "dead:wheel=4,at=3",
    "radius:wheel=1,scale=0.97",
    "radius:wheel=1,scale=1.05",
    "silence:at=4,len=1.0",
    "kill:at=4,restart=1.0",
    "flood:rate=2000",
)
REDUCED_SCENARIOS = ("paper-degraded-loaded",)
REDUCED_FAULTS = (
    "loss:p=0.1",
    "crc:p=0.1",
    "stuck:wheel=2,at=3",
    "dead:wheel=4,at=3",
    "radius:wheel=1,scale=0.97",
    "radius:wheel=3,scale=1.05",
    "silence:at=4,len=1.0",
    "kill:at=4,restart=1.0",
    "flood:rate=1000",
)
DISTANCE_LIMIT = 1.05
DETECT_LIMIT_TICKS = 2
CONTROLLERS = ("adaptive", "paper")
"""The logics a campaign can run (the firmware's --controller)."""
CONTROLLER = "adaptive"
"""The campaign's controller unless told otherwise: the default calibration's logic."""


def slug(spec: str) -> str:
    return re.sub(r"[^A-Za-z0-9.]+", "_", spec).strip("_")


@dataclass
class Baseline:
    off_m: float
    fault_free_m: float
    """The campaign's controller without a fault."""


def baselines(scenario: str, controller: str = CONTROLLER) -> Baseline:
    """Stopping distances with the WSP off and with the fault-free ``controller``."""
    from hil.offline import make_controller, run
    from plant_sim.params import load_params
    from plant_sim.scenario import load_scenario

    sc = load_scenario(scenario)
    params = load_params(sc.wagon)
    off = run(params, sc, None).series.stopping_distance_m
    fault_free = run(params, sc, make_controller(controller, sc)).series.stopping_distance_m
    return Baseline(float(off), float(fault_free))


def longest_out_of_fill_s(no: np.ndarray, nc: np.ndarray, t: np.ndarray) -> list[float]:
    """Longest uninterrupted time each bogie's applied valves were out of fill [s]:
    the longest run of consecutive samples with NO or NC energised, times the sample
    period (``no``/``nc``: (samples, bogies), ``t``: sample times [s])."""
    if len(t) < 2:
        return [0.0] * no.shape[1]
    dt = float(np.median(np.diff(t)))
    out = []
    for b in range(no.shape[1]):
        run = best = 0
        for x in (no[:, b] != 0) | (nc[:, b] != 0):
            run = run + 1 if x else 0
            best = max(best, run)
        out.append(round(best * dt, 3))
    return out


@dataclass(frozen=True, slots=True)
class Detection:
    """When a fault began and what first reacted, as the recorded buses show it."""

    visible: bool  # whether the criterion applies (the fault can be seen on the bus)
    onset_tick: int | None
    onset_by: str  # the evidence for the onset
    ticks: int | None  # reaction tick - onset tick (None: no reaction seen)
    by: str  # the evidence for the reaction
    note: str = ""  # why a fault is invisible, or what is missing

    @property
    def ok(self) -> bool:
        return (not self.visible) or (self.ticks is not None and self.ticks <= DETECT_LIMIT_TICKS)


INVISIBLE_WHY = {
    "delay": "invisible to the controller: in lockstep the plant waits for every command, "
    "a delay only costs wall time",
    "radius": "invisible to the controller: a wrong wheel diameter reads as a plausible speed",
}
DIRECTION_PLANT_WHY = (
    "invisible to the controller: only frames towards the plant are changed; "
    "the valve drivers hold the last command for 2 ticks, then fall back"
)


def _earliest(*events: fe.Event | None) -> fe.Event | None:
    seen = [e for e in events if e is not None]
    return min(seen, key=lambda e: e.tick) if seen else None


def detect(fault: Fault, run_dir: Path) -> Detection:
    """Detection of one fault from the run's two recorded buses (hil.fault_evidence)."""
    from hil.trace import read_trace

    routes = fe.Routes.from_dbc(Codec())
    plant_bus = fe.read_bus(run_dir / "trace.log", routes)
    fw_bus = fe.read_bus(run_dir / "trace_fw.log", routes)
    kind = fault.kind
    if not plant_bus or not fw_bus:
        missing = "trace.log" if not plant_bus else "trace_fw.log"
        return Detection(kind not in INVISIBLE_WHY, None, "", None, "", f"no {missing} recorded")
    onset: fe.Event | None = None
    if kind == "kill":
        onset = fe.kill_onset(fw_bus, routes, fault.get("at"))
    elif kind in ("stuck", "dead"):
        assert fault.wheel is not None
        onset = fe.encoder_freeze(fw_bus, routes, fault.wheel, whole_latch=kind == "stuck")
    elif kind == "radius":
        at = fault.params.get("at", 0.0)
        onset = fe.Event(math.ceil(at / TICK_S - 1e-9), math.nan, "the plant's fault time")
    else:
        delay_s = fault.get("ms") / 2000.0 if kind == "delay" else None
        inj = fe.gateway_injections(plant_bus, fw_bus, routes, delay_s)
        first = inj["plant"] if fault.direction == "plant" else inj["fw"]
        if first is not None:
            onset = fe.Event(first.tick, first.ts, "gateway: first frame " + first.describe())
    visible = kind not in INVISIBLE_WHY and not (kind != "kill" and fault.direction == "plant")
    note = INVISIBLE_WHY.get(kind, DIRECTION_PLANT_WHY if not visible else "")
    if onset is None:
        return Detection(visible, None, "", None, "", note or "the fault is not seen on the bus")
    if kind == "kill":
        truth = read_trace(run_dir / "trace.log")
        reaction = None
        if truth.has_truth:
            s = truth.series()
            until = fe.first_command_after(plant_bus, routes, onset.tick - 1)
            reaction = fe.fallback_reaction(s.t, s.no_cmd, s.nc_cmd, onset.tick, until)
    else:
        reaction = _earliest(
            fe.status_reaction(fw_bus, routes, onset.tick),
            fe.rejection_reaction(fw_bus, onset.ts) if not math.isnan(onset.ts) else None,
        )
    if reaction is None:
        return Detection(visible, onset.tick, onset.what, None, "", note or "no reaction seen")
    return Detection(
        visible, onset.tick, onset.what, reaction.tick - onset.tick, reaction.what, note
    )


def _json(path: Path) -> dict[str, Any]:
    try:
        return dict(json.loads(path.read_text()))
    except (OSError, ValueError):
        return {}


CRITERIA = {
    "distance": "stopping distance <= {limit:.2f} x the WSP off run of the same scenario "
    "(PlantTruthStop on the plant's bus; off: in-process `wsp sim`, which lockstep HIL "
    "reproduces exactly)",
    "safety_timer": "no valve pair out of fill longer than the safety timer "
    "({timer} s + one 0.1 s tick: a lost command stretches a hold by a tick), from the "
    "plant's count of its applied valves (PlantTruthValves)",
    "detection": "reacted within {ticks} ticks of the onset where the fault is visible: onset "
    "and reaction read from trace.log and trace_fw.log (hil.fault_evidence)",
    "processes": "firmware (its restart after a kill), plant and gateway exited with status 0",
    "safe_state": "the wagon stopped (PlantTruthStop) with every valve pair in fill at the end",
}


def judge(spec: str, run_dir: Path, metrics: dict[str, Any], base: Baseline) -> dict[str, Any]:
    """The campaign's row for one run: the evidence and each criterion's verdict."""
    from hil.trace import read_trace

    fault = parse_spec(spec).faults[0]
    safety_s = safety_timer_s(str(metrics.get("controller") or CONTROLLER))
    det = detect(fault, run_dir)
    out_of_fill = [0.0, 0.0, 0.0]
    end_in_fill = False
    trace_path = run_dir / "trace.log"
    if trace_path.is_file() and trace_path.stat().st_size:
        tr = read_trace(trace_path)
        if tr.has_truth:
            s = tr.series()
            if tr.longest_out_of_fill_s is not None:
                out_of_fill = [round(x, 3) for x in tr.longest_out_of_fill_s]
            else:  # a trace from a plant without PlantTruthValves: the sampled bits
                out_of_fill = longest_out_of_fill_s(s.no_cmd, s.nc_cmd, s.t)
            end_in_fill = bool(not s.no_cmd[-1].any() and not s.nc_cmd[-1].any())
    dist = metrics.get("stopping_distance_m")
    if dist is not None and not math.isfinite(dist):
        dist = None
    stayed_up = (
        metrics.get("firmware_exit") == 0
        and metrics.get("plant_exit") == 0
        and metrics.get("gateway_exit") == 0
    )
    if fault.kind == "kill" and "restart" in fault.params:
        stayed_up = stayed_up and len(metrics.get("firmware_exits", [])) >= 2
    criteria = {
        "distance": dist is not None and dist <= DISTANCE_LIMIT * base.off_m,
        "safety_timer": max(out_of_fill) <= safety_s + TICK_S + 1e-9,
        "detection": det.ok,
        "processes": bool(stayed_up),
        "safe_state": bool(end_in_fill and metrics.get("stopped") is True),
    }
    rejected: dict[str, int] = {}
    for p in sorted(run_dir.glob("firmware_stats*.json")):
        for k, v in _json(p).get("rejected", {}).items():
            rejected[k] = rejected.get(k, 0) + int(v)
    return {
        "scenario": metrics.get("scenario"),
        "fault": spec,
        "onset_tick": det.onset_tick,
        "onset_s": None if det.onset_tick is None else round(det.onset_tick * TICK_S, 3),
        "onset_by": det.onset_by,
        "visible_on_bus": det.visible,
        "detection_ticks": det.ticks,
        "detected_by": det.by,
        "detection_note": det.note,
        "gateway_onsets_s": _json(run_dir / "gateway_stats.json").get("onsets_s", {}),
        "firmware_rejected": rejected,
        "safe_state_reached": criteria["safe_state"],
        "stopping_distance_m": dist,
        "controller": metrics.get("controller"),
        "off_distance_m": round(base.off_m, 3),
        "fault_free_distance_m": round(base.fault_free_m, 3),
        "vs_off": None if dist is None else round(dist / base.off_m - 1.0, 4),
        "vs_fault_free": None if dist is None else round(dist / base.fault_free_m - 1.0, 4),
        "longest_out_of_fill_s": out_of_fill,
        "controller_stayed_up": criteria["processes"],
        "wall_time_s": metrics.get("wall_time_s"),
        "error": metrics.get("error"),
        "criteria": criteria,
        "failed": [k for k, ok in criteria.items() if not ok],
        "passed": all(criteria.values()),
        "run_dir": str(run_dir),
    }


def safety_timer_s(controller: str) -> float:
    """The safety timer of ``controller``'s calibration (the one the firmware runs)."""
    return load_calibration(calibration_path(controller)).safety_timer_s


def run_campaign(
    out: Path,
    scenarios: tuple[str, ...],
    faults: tuple[str, ...],
    *,
    controller: str = CONTROLLER,
    interface: str = "socketcan",
    channel: str = "vcan0",
    fault_channel: str = "vcan1",
    timeout_s: float = 300.0,
    firmware: str = "python",
) -> list[dict[str, Any]]:
    """Run the matrix here (the buses must exist); write faults.md and faults.json."""
    from hil.hil_run import NVM_FILE, HilError, HilSettings, run_hil

    for spec in faults:
        parse_spec(spec)  # bad specs fail before anything runs
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    t0 = time.monotonic()
    for scenario in scenarios:
        base = baselines(scenario, controller)
        for spec in faults:
            run_dir = out / scenario / slug(spec)
            (run_dir / NVM_FILE).unlink(missing_ok=True)  # every run starts unlearned
            st = HilSettings(
                scenario=scenario,
                controller=controller,
                mode="lockstep",
                interface=interface,
                channel=channel,
                out=run_dir,
                timeout_s=timeout_s,
                plots=False,
                truth_period_s=0.1,
                tick_latches_only=True,
                fault=spec,
                fault_channel=fault_channel,
                firmware=firmware,
            )
            try:
                _, metrics = run_hil(st)
            except (HilError, OSError) as exc:
                metrics = {"scenario": scenario, "controller": controller, "error": str(exc)}
            row = judge(spec, run_dir, metrics, base)
            rows.append(row)
            print(
                f"{scenario:28s} {spec:30s} detect {row['detection_ticks']!s:>5} "
                f"vs off {row['vs_off']!s:>8} out-of-fill {max(row['longest_out_of_fill_s'])} "
                f"{'PASS' if row['passed'] else 'FAIL'}",
                flush=True,
            )
    summary = {
        "controller": controller,
        "runs": len(rows),
        "passed": sum(r["passed"] for r in rows),
        "wall_time_s": round(time.monotonic() - t0, 1),
        "safety_timer_s": safety_timer_s(controller),
        "rows": rows,
    }
    (out / "faults.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "faults.md").write_text(markdown(rows, summary))
    return rows


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "NO"
    if isinstance(x, float):
        return f"{x:.1f}"
    return str(x)


def _pct(x: Any) -> str:
    """A ratio minus one (e.g. distance vs off) as a signed percentage."""
    return "-" if x is None else f"{x:+.1%}"


def _detection_cell(r: dict[str, Any]) -> str:
    ticks = r["detection_ticks"]
    if not r["visible_on_bus"]:
        seen = "" if ticks is None else f"; reacted after {ticks} ({r['detected_by']})"
        return f"{r['detection_note']}{seen}"
    if ticks is None:
        return f"NOT DETECTED ({r['detection_note'] or 'no reaction seen'})"
    return f"{ticks} ({r['detected_by']})"


def markdown(rows: list[dict[str, Any]], summary: dict[str, Any]) -> str:
    timer = summary["safety_timer_s"]
    controller = summary.get("controller", CONTROLLER)
    lines = [
        "# WSP fault campaign",
        "",
        f"Controller `{controller}`. {summary['passed']} of {summary['runs']} runs pass. "
        "A run passes when every criterion holds; each rests on this evidence:",
        "",
        *(
            f"- **{name}**: "
            + text.format(limit=DISTANCE_LIMIT, timer=timer, ticks=DETECT_LIMIT_TICKS)
            for name, text in CRITERIA.items()
        ),
        "",
        "Onset: the first frame the gateway changed (trace.log against trace_fw.log), the "
        "first frozen reading of a plant encoder fault, the first Sync a killed firmware "
        "did not answer. Reaction: a new fault bit in WspStatus, the board's frame checks "
        "rejecting a frame, or (kill) the valve drivers in fill in the truth frames. "
        "Ticks of 100 ms; a frame counts in the tick of the latest Sync before it.",
        "",
        "| scenario | fault | onset [tick] | detection [ticks] (reaction) | safe state "
        f"| distance [m] | vs off | vs {controller} fault-free | longest out of fill [s] "
        "| stayed up | pass |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        onset = "-" if r["onset_tick"] is None else f"{r['onset_tick']} ({r['onset_by']})"
        verdict = "yes" if r["passed"] else "NO: " + ", ".join(r["failed"])
        lines.append(
            f"| {r['scenario']} | `{r['fault']}` | {onset} | {_detection_cell(r)} "
            f"| {_fmt(r['safe_state_reached'])} | {_fmt(r['stopping_distance_m'])} "
            f"| {_pct(r['vs_off'])} | {_pct(r['vs_fault_free'])} "
            f"| {','.join(str(x) for x in r['longest_out_of_fill_s'])} "
            f"| {_fmt(r['controller_stayed_up'])} | {verdict} |"
        )
    lines.append("")
    return "\n".join(lines)

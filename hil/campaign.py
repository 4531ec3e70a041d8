"""The fault campaign behind `wsp faults`: every single fault of the matrix, one HIL run
each (`wsp hil --fault`), judged against the safety criteria, as Markdown + JSON.

For each run: when the fault started (plant time), how many ticks until something
noticed it (the controller's fault bits, or the valve drivers' fallback when the
controller is silenced or dead, or the adapter's frame checks), whether the safe state
was reached, the stopping distance against the WSP `off` and the fault-free `paper`
runs of the same scenario (in-process `wsp sim`, which lockstep HIL reproduces
exactly), the longest uninterrupted time any valve pair spent out of fill (applied
valves, from the plant's truth frames), and whether the processes stayed up.

Criteria (a run passes when all hold):
- stopping distance <= 1.05 x the distance with the WSP off;
- no valve pair out of fill for longer than the safety timer (5 s, +0.1 s sampling);
- detected within 2 ticks where the fault is visible on the bus;
- firmware (or its restart), plant and gateway ended cleanly.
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
from firmware.calibration import load_calibration
from firmware.faults import NOT_READY, describe
from hil.faults import parse_spec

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
NOT_VISIBLE = ("delay", "radius")  # plausible on the bus: nothing to detect there
ADAPTER_DETECTED = ("dup", "flood")  # rejected frame by frame by the adapter's checks
PLANT_DETECTED = ("kill",)  # the board is not running: the valve drivers act


def slug(spec: str) -> str:
    return re.sub(r"[^A-Za-z0-9.]+", "_", spec).strip("_")


@dataclass
class Baseline:
    off_m: float
    paper_m: float


def baselines(scenario: str) -> Baseline:
    """Stopping distances with the WSP off and with the fault-free paper controller."""
    from hil.offline import run
    from hil.paper_controller import PaperController
    from plant_sim.params import load_params
    from plant_sim.scenario import load_scenario

    sc = load_scenario(scenario)
    params = load_params(sc.wagon)
    off = run(params, sc, None).series.stopping_distance_m
    paper = run(params, sc, PaperController.from_scenario(sc)).series.stopping_distance_m
    return Baseline(float(off), float(paper))


def longest_out_of_fill_s(no: np.ndarray, nc: np.ndarray, t: np.ndarray) -> list[float]:
    """Longest uninterrupted time each bogie's applied valves were out of fill."""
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


def _fw_logs(run_dir: Path) -> list[dict[str, Any]]:
    logs = []
    for p in sorted(run_dir.glob("firmware_stats*.json")):
        try:
            logs.append(json.loads(p.read_text()))
        except (OSError, ValueError):
            pass
    return logs


def _first_fault_tick(logs: list[dict[str, Any]], from_tick: int) -> tuple[int, int] | None:
    for st in logs:
        for tick, faults in st.get("fault_log", []):
            if tick >= from_tick and faults & ~NOT_READY:
                return int(tick), int(faults)
    return None


def judge(spec: str, run_dir: Path, metrics: dict[str, Any], base: Baseline) -> dict[str, Any]:
    """The campaign's row for one run."""
    from hil.trace import read_trace

    fault = parse_spec(spec).faults[0]
    kind = fault.kind
    safety_s = load_calibration().safety_timer_s
    gw: dict[str, Any] = {}
    if (run_dir / "gateway_stats.json").exists():
        gw = json.loads((run_dir / "gateway_stats.json").read_text())
    plant: dict[str, Any] = {}
    if (run_dir / "plant_stats.json").exists():
        plant = json.loads((run_dir / "plant_stats.json").read_text())
    logs = _fw_logs(run_dir)
    onset = fault.onset_s
    if kind == "kill":
        ev = [e for e in metrics.get("fault_events", []) if e["event"] == "kill"]
        onset = ev[0]["plant_time_s"] if ev else onset
    elif onset is None or kind in ("loss", "dup", "crc", "flood"):
        onset = gw.get("onsets_s", {}).get(fault.text, onset if onset is not None else 0.0)
    if onset is None:
        onset = 0.0
    onset_tick = int(math.floor(onset / TICK_S + 1e-9))
    detected_by = ""
    detect_ticks: float | None = None
    codes: list[str] = []
    if kind in PLANT_DETECTED:
        # Counted from the last valid command the plant got: the kill is seen by the
        # recorder a few ticks late in lockstep, so its own time stamp is no reference.
        times = plant.get("fallback_times_s", [])
        after = plant.get("fallback_after_s", [])
        fb = [(t, a) for t, a in zip(times, after, strict=False) if t >= onset - 1e-9]
        if fb:
            detect_ticks = round(fb[0][1] / TICK_S, 1)
            detected_by = "valve drivers (fallback, from the last command)"
    elif kind in ADAPTER_DETECTED:
        rejected: dict[str, int] = {}
        for st in logs:
            for k, v in st.get("rejected", {}).items():
                rejected[k] = rejected.get(k, 0) + v
        rejected_plant = plant.get("rejected", {})
        if rejected or rejected_plant:
            detect_ticks = 0
            detected_by = "frame checks on arrival"
            codes = sorted(set(rejected) | set(rejected_plant))
    else:
        hit = _first_fault_tick(logs, onset_tick)
        if hit is not None:
            detect_ticks = hit[0] - onset_tick
            codes = describe(hit[1] & ~NOT_READY)
            detected_by = "controller fault bits"
    visible = kind not in NOT_VISIBLE
    # Valves, from the plant's truth frames (applied, after latency and fallback).
    out_of_fill = [0.0, 0.0, 0.0]
    end_in_fill = False
    trace_path = run_dir / "trace.log"
    if trace_path.exists():
        tr = read_trace(trace_path)
        if tr.has_truth:
            s = tr.series()
            out_of_fill = longest_out_of_fill_s(s.no_cmd, s.nc_cmd, s.t)
            end_in_fill = bool(not s.no_cmd[-1].any() and not s.nc_cmd[-1].any())
    within_timer = max(out_of_fill) <= safety_s + 0.1 + 1e-9
    dist = metrics.get("stopping_distance_m")
    vs_off = None if dist is None else round(dist / base.off_m - 1.0, 4)
    vs_paper = None if dist is None else round(dist / base.paper_m - 1.0, 4)
    stayed_up = (
        metrics.get("firmware_exit") == 0
        and metrics.get("plant_exit") == 0
        and metrics.get("gateway_exit") == 0
    )
    if kind == "kill" and "restart" in fault.params:
        stayed_up = stayed_up and len(metrics.get("firmware_exits", [])) >= 2
    safe = bool(within_timer and end_in_fill and metrics.get("stopped") is True)
    detect_ok = (not visible) or (detect_ticks is not None and detect_ticks <= DETECT_LIMIT_TICKS)
    dist_ok = dist is not None and dist <= DISTANCE_LIMIT * base.off_m
    return {
        "scenario": metrics.get("scenario"),
        "fault": spec,
        "onset_s": round(onset, 3),
        "visible_on_bus": visible,
        "detection_ticks": detect_ticks,
        "detected_by": detected_by,
        "fault_codes": codes,
        "safe_state_reached": safe,
        "stopping_distance_m": dist,
        "off_distance_m": round(base.off_m, 3),
        "paper_distance_m": round(base.paper_m, 3),
        "vs_off": vs_off,
        "vs_paper": vs_paper,
        "longest_out_of_fill_s": out_of_fill,
        "controller_stayed_up": bool(stayed_up),
        "wall_time_s": metrics.get("wall_time_s"),
        "passed": bool(safe and detect_ok and dist_ok and stayed_up),
        "run_dir": str(run_dir),
    }


def run_campaign(
    out: Path,
    scenarios: tuple[str, ...],
    faults: tuple[str, ...],
    *,
    interface: str = "socketcan",
    channel: str = "vcan0",
    fault_channel: str = "vcan1",
    timeout_s: float = 300.0,
) -> list[dict[str, Any]]:
    """Run the matrix here (the buses must exist); write faults.md and faults.json."""
    from hil.hil_run import HilError, HilSettings, run_hil

    for spec in faults:
        parse_spec(spec)  # bad specs fail before anything runs
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    t0 = time.monotonic()
    for scenario in scenarios:
        base = baselines(scenario)
        for spec in faults:
            run_dir = out / scenario / slug(spec)
            st = HilSettings(
                scenario=scenario,
                controller="paper",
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
            )
            try:
                _, metrics = run_hil(st)
            except (HilError, OSError) as exc:
                metrics = {"scenario": scenario, "error": str(exc)}
            row = judge(spec, run_dir, metrics, base)
            rows.append(row)
            print(
                f"{scenario:28s} {spec:30s} detect {row['detection_ticks']!s:>5} "
                f"vs off {row['vs_off']!s:>8} out-of-fill {max(row['longest_out_of_fill_s'])} "
                f"{'PASS' if row['passed'] else 'FAIL'}",
                flush=True,
            )
    summary = {
        "runs": len(rows),
        "passed": sum(r["passed"] for r in rows),
        "wall_time_s": round(time.monotonic() - t0, 1),
        "safety_timer_s": load_calibration().safety_timer_s,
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


def markdown(rows: list[dict[str, Any]], summary: dict[str, Any]) -> str:
    lines = [
        "# WSP fault campaign",
        "",
        f"{summary['passed']} of {summary['runs']} runs pass. Criteria: stopping distance "
        f"<= {DISTANCE_LIMIT:.2f} x WSP off; no valve pair out of fill longer than the "
        f"safety timer ({summary['safety_timer_s']} s); detected within "
        f"{DETECT_LIMIT_TICKS} ticks where visible on the bus; no process crashed.",
        "",
        "| scenario | fault | detection [ticks] | by | safe state | distance [m] "
        "| vs off | vs paper | longest out of fill [s] | stayed up | pass |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        det = (
            _fmt(r["detection_ticks"])
            if r["visible_on_bus"]
            else (f"not visible ({_fmt(r['detection_ticks'])})")
        )
        lines.append(
            f"| {r['scenario']} | `{r['fault']}` | {det} | {r['detected_by'] or '-'} "
            f"| {_fmt(r['safe_state_reached'])} | {_fmt(r['stopping_distance_m'])} "
            f"| {_pct(r['vs_off'])} | {_pct(r['vs_paper'])} "
            f"| {','.join(str(x) for x in r['longest_out_of_fill_s'])} "
            f"| {_fmt(r['controller_stayed_up'])} | {_fmt(r['passed'])} |"
        )
    lines.append("")
    return "\n".join(lines)

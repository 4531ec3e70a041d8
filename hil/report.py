"""The metrics and plots of a run, made from its trace alone (`wsp report`).

With plant truth frames in the trace, the figures are exactly those of `wsp hil`
(`hil.metrics.compute_metrics` on the Series of `hil.trace.read_trace`). Without
them (a trace of a real board, or one recorded on the controller's side only), what
can be had from the controller's own frames is reported: valve cycles and time out
of fill from the ValveCommands (exact), and estimates from WspStatus.VEst and
WspCreep (the controller's view, named `estimated_*`); the figures that need the
plant are null, and `notes` says why. `ideal_stopping_distance_m` needs the
scenario (it is a simulation of the ideal wagon on that rail): given by name, or
taken from a `wsp hil` run folder's metrics.json; otherwise null, with a note.
Either way `diagnostics` holds what the board's WspDiag frames say (its logic, the
NVM result and wheel factors it started with, the factors it ended with).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from can_dbc import N_BOGIES, N_WHEELSETS, SYNC_PERIOD_S
from hil.metrics import LOCK_RATIO, LOCK_SPEED_MPS, compute_metrics
from hil.trace import TraceError, TraceRun, read_trace, trace_in

TRUTH_ONLY_KEYS = (
    "stopping_distance_m",
    "stopping_time_s",
    "adhesion_utilisation",
    "air_consumed_nl",
    "min_aux_reservoir_bar",
    "max_cylinder_bar",
    "locked_time_s",
    "first_lock_s",
    "max_creep",
)


def _scenario_for(path: Path, name: str | None, notes: list[str]) -> Any:
    from plant_sim.scenario import load_scenario

    if name:
        return load_scenario(name)
    metrics = path.parent / "metrics.json"
    if metrics.is_file():
        try:
            known = json.loads(metrics.read_text())
        except (OSError, ValueError):
            known = {}
        for key in ("scenario_file", "scenario"):
            ref = known.get(key)
            if isinstance(ref, str):
                try:
                    sc = load_scenario(ref)
                except (ValueError, OSError):
                    continue
                notes.append(f"scenario {sc.name} taken from {metrics}")
                return sc
    notes.append(
        "ideal_stopping_distance_m needs the scenario (give --scenario NAME): reported as null"
    )
    return None


def _controller_times(run: TraceRun, stamps: list[float]) -> np.ndarray:
    """Plant time of controller frames: from the Sync frames' SimTime around them when
    the trace has Syncs, else seconds since the first frame."""
    ts = np.asarray(stamps, dtype=float)
    if len(run.sync_times) >= 2:
        s_ts = np.asarray([s[0] for s in run.sync_times])
        s_t = np.asarray([s[2] / 1000.0 for s in run.sync_times])
        return s_t[0] + (ts - s_ts[0]) if len(s_ts) < 2 else np.interp(ts, s_ts, s_t)
    return ts - run.first_timestamp


def thinned_truth_note(run: TraceRun, truth_t: np.ndarray) -> str | None:
    """What the truth frames cannot see, when they are further apart than the shortest
    valve pulse the trace's ValveCommands carry: the applied valves are sampled once a
    frame, so a fill or release shorter than the period can fall between two frames
    and is missing from valve_cycles and time_out_of_fill_s."""
    pulses = [p for vc in run.valve_commands for p in vc.pulse_ms if p > 0]
    if not pulses or len(truth_t) < 2:
        return None
    period_ms = int(round(float(np.median(np.diff(truth_t))) * 1000.0))
    shortest = min(pulses)
    if shortest >= period_ms:
        return None
    return (
        f"truth frames every {period_ms} ms, valve pulses down to {shortest} ms: "
        f"valve_cycles and time_out_of_fill_s sample the applied valves every "
        f"{period_ms} ms and miss a pulse that falls between two frames (record "
        "every plant step: wsp hil without --truth-period)"
    )


def controller_metrics(run: TraceRun, notes: list[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Metrics from WspStatus, WspCreep and ValveCommand alone; and the series to plot."""
    vcs = [vc for vc in run.valve_commands]
    if vcs and len(vcs) > 1 and vcs[-1].no == (0,) * N_BOGIES and vcs[-1].nc == (0,) * N_BOGIES:
        vcs = vcs[:-1]  # the safe-state command at SIGTERM is not a tick
    m: dict[str, Any] = {k: None for k in TRUTH_ONLY_KEYS}
    m["stopped"] = None
    m["ideal_stopping_distance_m"] = None
    plot: dict[str, Any] = {}
    if vcs:
        no = np.asarray([vc.no for vc in vcs], dtype=int)
        nc = np.asarray([vc.nc for vc in vcs], dtype=int)
        pulse_s = np.asarray([vc.pulse_ms for vc in vcs], dtype=float) / 1000.0
        fill = (no == 0) & (nc == 0)
        # A fill with a pulse holds after it: it ends the tick out of fill.
        pulsed = fill & (pulse_s > 0)
        ends_in_fill = fill & ~pulsed
        cycles = (
            (ends_in_fill[:-1] & ~fill[1:]).sum(axis=0)
            + (~fill[0]).astype(int)
            + pulsed.sum(axis=0)
        )
        m["valve_cycles"] = [int(c) for c in cycles]
        out_s = np.where(fill, np.where(pulsed, SYNC_PERIOD_S - pulse_s, 0.0), SYNC_PERIOD_S)
        m["time_out_of_fill_s"] = [round(float(x), 3) for x in out_s.sum(axis=0)]
        plot["vc_t"] = _controller_times(run, [vc.timestamp for vc in vcs])
        plot["no"], plot["nc"] = no, nc
    else:
        m["valve_cycles"] = m["time_out_of_fill_s"] = None
        notes.append("no ValveCommand frames: valve figures not computed")
    status = run.status
    if status:
        t = _controller_times(run, [s.timestamp for s in status])
        v = np.asarray([s.v_est for s in status])
        plot["t"], plot["v_est"] = t, v
        moving = v > LOCK_SPEED_MPS
        if any(s.creep is not None for s in status):
            creep = np.asarray([s.creep if s.creep else (math.nan,) * N_WHEELSETS for s in status])
            plot["creep"] = creep
            with np.errstate(invalid="ignore"):
                mc = np.where(moving[:, None], creep, -np.inf).max(axis=0)
                locked = ((creep > 1.0 - LOCK_RATIO) & moving[:, None]).any(axis=1)
            m["estimated_max_creep"] = [round(float(c), 4) if np.isfinite(c) else None for c in mc]
            m["estimated_locked_time_s"] = round(float(locked.sum() * SYNC_PERIOD_S), 3)
        ready = np.nonzero(v > 0)[0]
        if len(ready):
            start = ready[0]
            after = np.nonzero(v[start:] <= 0.0)[0]
            end = start + after[0] if len(after) else len(v) - 1
            dist = float(np.sum(v[start:end]) * SYNC_PERIOD_S)
            m["estimated_distance_m"] = round(dist, 3)
            m["estimated_stop_s"] = round(float(t[end]), 3) if len(after) else None
        m["faults_seen"] = sorted({s.faults for s in status if s.faults})
    else:
        notes.append("no WspStatus frames: no controller speed estimate")
    notes.append(
        "no plant truth frames in this trace: "
        + ", ".join(TRUTH_ONLY_KEYS)
        + " need them and are null; estimated_* come from the controller's own "
        "WspStatus.VEst and WspCreep (its estimate, not the plant's truth); "
        "estimated_distance_m integrates VEst from the first estimate to VEst = 0"
    )
    return m, plot


def diagnostics_summary(run: TraceRun) -> dict[str, Any] | None:
    """What the board's diagnostics say (None when the trace has none): its logic, the
    NVM result and factors it powered up with, the factors and learned flags at the end."""
    if not run.diagnostics:
        return None
    first, last = run.diagnostics[0], run.diagnostics[-1]
    start = first if first.startup else None
    return {
        "logic": last.logic,
        "nvm_load": first.nvm_load,
        "wheel_factors_start": None if start is None else list(start.factors),
        "wheel_factors_end": list(last.factors),
        "learned_end": list(last.learned),
        "frames": len(run.diagnostics),
    }


def make_report(
    path_or_dir: str | Path,
    *,
    scenario: str | None = None,
    out: Path | None = None,
    plots: bool = True,
) -> tuple[dict[str, Any], list[Path]]:
    """Metrics (also written to OUT/metrics.json) and figures (OUT/plots/) of a trace."""
    path = trace_in(path_or_dir)
    run = read_trace(path)
    if run.frames == 0:
        raise TraceError(f"{path}: no CAN frames in this trace")
    notes: list[str] = []
    sc = _scenario_for(path, scenario, notes)
    params = None
    if sc is not None:
        from plant_sim.params import load_params

        params = load_params(sc.wagon)
    written: list[Path] = []
    out_dir = out if out is not None else _default_out(path_or_dir, path)
    label = "trace"
    if run.has_truth:
        series = run.series()
        ideal = math.nan
        if sc is not None and params is not None:
            from hil.offline import run as run_offline

            ideal = run_offline(params, sc, None, ideal=True).series.stopping_distance_m
        metrics = compute_metrics(series, ideal)
        if sc is None:
            metrics["ideal_stopping_distance_m"] = None
            metrics["adhesion_utilisation"] = None
        if not series.stopped:
            notes.append("no PlantTruthStop frame: the wagon did not stop in this trace")
        thinned = thinned_truth_note(run, series.t)
        if thinned is not None:
            notes.append(thinned)
        metrics["source"] = "plant truth frames"
        if plots:
            written = _truth_plots(series, params, out_dir / "plots", label, notes)
    else:
        metrics, plot = controller_metrics(run, notes)
        metrics["source"] = "controller frames (WspStatus, WspCreep, ValveCommand)"
        if plots:
            written = _controller_plots(plot, out_dir / "plots")
    metrics.update(
        {
            "trace": str(path),
            "scenario": None if sc is None else sc.name,
            "frames": run.frames,
            "unknown_frames": run.unknown_frames,
            "rejected_frames": run.rejected,
            "valve_command_frames": len(run.valve_commands),
            "diagnostics": diagnostics_summary(run),
            "notes": notes,
        }
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics, written


def _default_out(given: str | Path, path: Path) -> Path:
    if Path(given).is_dir():
        return Path(given) / "report"
    stem = path.name.split(".")[0]
    return path.parent / f"{stem}-report"


def _truth_plots(series: Any, params: Any, out: Path, label: str, notes: list[str]) -> list[Path]:
    from hil import plots

    out.mkdir(parents=True, exist_ok=True)
    written = []
    if params is not None:
        written.append(plots.fig8_adhesion(params, out / "fig08_adhesion.png"))
    else:
        notes.append("fig08 (adhesion curves) needs the scenario's wagon: not drawn")
    written.append(plots.fig9_speeds(series, out / "fig09_speeds.png", f"Speeds, {label}"))
    written.append(
        plots.fig11_pressures(series, out / "fig11_pressures.png", f"Brake cylinders, {label}")
    )
    written.append(
        plots.fig12_decel_distance({label: series}, out / "fig12_decel_distance.png", label)
    )
    return written


def _controller_plots(plot: dict[str, Any], out: Path) -> list[Path]:
    """The controller's view: VEst and wheel speeds VEst (1 - creep); valve modes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if "t" in plot:
        fig, ax = plt.subplots(figsize=(9, 4.5))
        if "creep" in plot:
            for j in range(N_WHEELSETS):
                w = plot["v_est"] * (1.0 - plot["creep"][:, j])
                ax.plot(plot["t"], w * 3.6, lw=0.9, label=f"wheelset {j + 1} (VEst (1 - creep))")
        ax.plot(plot["t"], plot["v_est"] * 3.6, "k", lw=2.0, label="VEst")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("speed [km/h]")
        ax.set_title("Controller's speed estimates (WspStatus, WspCreep)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        p = out / "controller_speeds.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    if "vc_t" in plot:
        mode = np.where(
            plot["no"] == 0, np.where(plot["nc"] == 0, 0, 3), np.where(plot["nc"] == 0, 1, 2)
        )
        fig, axes = plt.subplots(N_BOGIES, 1, figsize=(9, 6), sharex=True)
        for b, ax in enumerate(axes):
            ax.step(plot["vc_t"], mode[:, b], "r", where="post", lw=0.8)
            ax.set_yticks([0, 1, 2, 3], ["fill", "hold", "release", "both"])
            ax.set_ylim(-0.2, 3.5)
            ax.set_title(f"bogie {b + 1}: commanded valve mode", fontsize=9)
            ax.grid(True, alpha=0.3)
        axes[-1].set_xlabel("time [s]")
        fig.tight_layout()
        p = out / "controller_valves.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written

"""What a realtime HIL run on dry rail may show of the paper's logic: shared by the
Python and C firmware tests. Not a test module itself (no test_ prefix)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from firmware.process import calibration_for
from hil.trace import read_trace


def edge_timing_creep_speed_mps() -> float:
    """The speed below which the paper's edge-to-edge measurement alone can read its
    lowest-band creep threshold on a wagon that does not slide.

    Each wheelset's speed is the mean over its own window, from its latest edge before
    the previous sample to its latest edge before this one; the windows of two
    wheelsets end up to one pulse interval (pitch / v) apart. Decelerating at a, their
    speeds then differ by up to a * pitch / v, a creep of a * pitch / v**2. With the
    estimator's bound |a_min| (eq 16: v_est falls no faster; on dry rail it follows
    the wagon) that reaches the 0-12 km/h threshold below v = sqrt(a * pitch / thr).
    Where a tick falls between two samples decides which readings it takes, so in
    realtime (ticks at any phase of the plant's samples) such a release may or may
    not happen; lockstep ticks always at the same phase (docs/physics.md, Encoders)."""
    cal = calibration_for("paper", None)
    pitch_m = 2 * math.pi * cal.wheel_radius_m[0] / cal.pulses_per_rev
    thr = cal.creep_threshold_pct[0] / 100
    return math.sqrt(abs(cal.a_min_mps2) * pitch_m / thr)


def assert_no_release_above_edge_timing_speed(trace_path: Path) -> None:
    """Dry rail: the paper's logic takes no bogie out of fill, except below
    ``edge_timing_creep_speed_mps`` (v_est of the same tick, WspStatus). A failure
    names the plant's valve-driver fallbacks of the run (plant_stats.json beside the
    trace): a starved plant (a loaded machine) shows there."""
    v_floor = edge_timing_creep_speed_mps()
    stats_path = trace_path.parent / "plant_stats.json"
    plant = json.loads(stats_path.read_text()) if stats_path.exists() else {}
    fallbacks = plant.get("fallback_times_s", "no plant_stats.json")
    assert 0.8 < v_floor < 1.4  # 3-5 km/h: the bound is about the cut-off, not the stop
    trace = read_trace(trace_path)
    v_est_at = {s.tick: s.v_est for s in trace.status}
    for vc in trace.valve_commands:
        if vc.no != (0, 0, 0) or vc.nc != (0, 0, 0):
            assert v_est_at[vc.tick] < v_floor, (
                f"tick {vc.tick}: NO {vc.no} NC {vc.nc} at v_est {v_est_at[vc.tick]:.3f} m/s, "
                f"at or above {v_floor:.3f} m/s; plant fallbacks at [s]: {fallbacks}"
            )

"""The controller core closed-loop against the plant: what the paper's controller must do.

Over every scenario in plant_sim/scenarios, run in-process as `wsp sim` runs them
(hil.offline.run with PaperController, and the `off` and `ideal` references):

- `paper` never locks a wheelset (locked_time_s == 0) on the degraded-rail scenarios;
- its stopping distance is never longer than `off`'s, and strictly shorter wherever
  `off` locks;
- on dry rail it never releases;
- on the paper's case it modulates each bogie's cylinder pressure (down and up
  several times while braking), and the bogies do not move in lockstep;
- fixed point vs the float reference (tests/float_reference.py) on the same per-tick
  readings (PaperController.log): identical valve decisions except where a float
  creep lies within the documented fixed-point bound of the threshold (or v_est
  within its bound of a band edge / the cut-off), and v_est, wheel speeds and creep
  inside their documented bounds (firmware.fixed, firmware.estimator);
- no plant truth reaches the controller: it runs the same on an object carrying only
  the three encoder reading lists, and the same again open loop on recorded readings
  with no plant at all;
- the scenario's valve latency is honoured to the step.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from float_reference import FloatCore

import hil.offline
from firmware import fixed
from firmware.faults import NOT_READY
from firmware.slide_logic import NC_CMD_OF_STATE, NO_CMD_OF_STATE
from hil.metrics import compute_metrics
from hil.offline import RunResult, run
from hil.paper_controller import PaperController
from plant_sim.params import load_params
from plant_sim.plant import Plant
from plant_sim.scenario import list_scenarios, load_scenario

SCENARIOS = list_scenarios()
NO_LOCK = ("paper-degraded-loaded", "degraded-loaded-120", "degraded-empty", "adhesion-drop-loaded")
Q = 65536.0
E_V = fixed.SPEED_ERROR_MPS
E_A = fixed.ACCEL_DT_ERROR_MPS
LOG_FIELDS = 49  # PaperController.log: k, 24 inputs, 24 outputs


@dataclass
class Runs:
    name: str
    ideal: RunResult
    off: RunResult
    off_m: dict[str, Any]
    paper: RunResult
    paper_m: dict[str, Any]
    pc: PaperController
    log: list[tuple[int, ...]]


@functools.cache
def runs(name: str) -> Runs:
    sc = load_scenario(name)
    params = load_params(sc.wagon)
    ideal = run(params, sc, None, ideal=True)
    d_ideal = ideal.series.stopping_distance_m
    off = run(params, sc, None)
    pc = PaperController.from_scenario(sc)
    log: list[tuple[int, ...]] = []
    pc.log = log
    paper = run(params, sc, pc)
    return Runs(
        name,
        ideal,
        off,
        compute_metrics(off.series, d_ideal),
        paper,
        compute_metrics(paper.series, d_ideal),
        pc,
        log,
    )


def test_scenarios_present() -> None:
    assert set(NO_LOCK) | {"paper-dry-loaded"} <= set(SCENARIOS)


@pytest.mark.parametrize("name", NO_LOCK)
def test_paper_never_locks(name: str) -> None:
    r = runs(name)
    assert r.off_m["locked_time_s"] > 0.0, "scenario should lock without WSP"
    assert r.paper_m["stopped"]
    assert r.paper_m["locked_time_s"] == 0.0


@pytest.mark.parametrize("name", SCENARIOS)
def test_paper_not_longer_than_off(name: str) -> None:
    r = runs(name)
    if not r.off_m["stopped"]:  # a scenario that does not brake to a stop
        pytest.skip("off does not stop: no distance to compare")
    assert r.paper_m["stopped"]
    d_paper = r.paper_m["stopping_distance_m"]
    d_off = r.off_m["stopping_distance_m"]
    assert d_paper <= d_off
    if r.off_m["locked_time_s"] > 0.0:
        assert d_paper < d_off
    # and never beyond the physical limit
    assert d_paper >= r.paper_m["ideal_stopping_distance_m"]


def test_dry_never_releases() -> None:
    r = runs("paper-dry-loaded")
    assert r.paper_m["valve_cycles"] == [0, 0, 0]
    assert r.paper.plant.valve_cycles == [0, 0, 0]
    for row in r.log:
        assert not any(row[25:31]), f"valve energised at tick {row[0]}"


def down_up_cycles(p: np.ndarray, delta: float) -> int:
    """Falls of at least ``delta`` from a running maximum each followed by a rise of
    at least ``delta`` from the running minimum."""
    cycles = 0
    falling = False
    hi = lo = float(p[0])
    for x in p:
        x = float(x)
        if not falling:
            hi = max(hi, x)
            if x <= hi - delta:
                falling, lo = True, x
        else:
            lo = min(lo, x)
            if x >= lo + delta:
                cycles += 1
                falling, hi = False, x
    return cycles


def test_degraded_pressure_modulated_per_bogie() -> None:
    r = runs("paper-degraded-loaded")
    s = r.paper.series
    braking = (s.t >= s.t_brake) & (s.t <= s.t_stop)
    p = s.p_cyl[braking]
    nc = s.nc_cmd[braking]
    for b in range(3):
        assert down_up_cycles(p[:, b], 0.1) >= 3, f"bogie {b + 1} not modulated"
        assert nc[:, b].any(), f"bogie {b + 1} never vented"
    for a, b in ((0, 1), (0, 2), (1, 2)):
        assert (nc[:, a] != nc[:, b]).any(), f"bogies {a + 1} and {b + 1} commanded alike"
        assert np.abs(p[:, a] - p[:, b]).max() > 0.1, f"bogies {a + 1}, {b + 1} same pressure"


# --- fixed vs float over whole scenarios ---------------------------------------------------
@dataclass
class Agreement:
    ticks: int = 0
    decisions: int = 0  # bogie-ticks compared
    releases: int = 0  # of which RELEASE
    excused_threshold: int = 0  # bogie-ticks: a float creep within its bound of the threshold
    excused_edge: int = 0  # bogie-ticks: v_est within its bound of a band edge / cut-off


def decode(row: tuple[int, ...]) -> dict[str, Any]:
    assert len(row) == LOG_FIELDS, "PaperController.log layout changed: update decode()"
    return {
        "k": row[0],
        "count": list(row[1:7]),
        "edge": list(row[7:13]),
        "sample": list(row[13:19]),
        "valid": list(row[19:25]),
        "no": list(row[25:28]),
        "nc": list(row[28:31]),
        "v_est": row[31],
        "wheel_speed": list(row[32:38]),
        "creep": list(row[38:44]),
        "bogie_state": list(row[44:47]),
        "faults": row[47],
        "tick": row[48],
    }


def compare_with_float(r: Runs) -> Agreement:
    cal = r.pc.board.calibration
    ref = FloatCore(
        cal.wheel_radius_m,
        cal.pulses_per_rev,
        cal.tick_period_s,
        cal.a_min_mps2,
        cal.cutoff_speed_kmh,
        cal.band_lower_kmh,
        cal.creep_threshold_pct,
        cal.reference_rank,
    )
    edges = ref.bands[1:] + [ref.cutoff]
    agg = Agreement()
    b = E_V  # v_est error bound (firmware.estimator)
    for row in r.log:
        d = decode(row)
        ctx = f"{r.name} tick {d['k']}"
        was_ready = ref.v_ready
        fo = ref.step(d["count"], d["edge"], d["sample"], d["valid"])
        agg.ticks += 1
        if not fo.v_ready:
            assert d["faults"] & NOT_READY, ctx
            assert d["bogie_state"] == [1, 1, 1] and not any(d["no"] + d["nc"]), ctx
            continue
        assert not d["faults"] & NOT_READY, ctx
        if any(fo.fresh) and (not was_ready or fo.branch_margin > b + E_A + E_V):
            b = E_V
        else:
            b = max(E_V, b + E_A)
        ve = fo.v_est
        assert abs(d["v_est"] / Q - ve) <= b + 1e-12, (ctx, b)
        cb = [0.0] * 6
        for j in range(6):
            if not fo.ready[j]:
                continue
            assert abs(d["wheel_speed"][j] / Q - fo.speed[j]) <= E_V, (ctx, j)
            cb[j] = fixed.creep_error_bound(ve, fo.speed[j], b, E_V)
            if math.isfinite(cb[j]):
                assert abs(d["creep"][j] / Q - fo.creep[j]) <= cb[j] + 1e-12, (ctx, j)
        if any(abs(ve - e) <= b + fixed.SPEED_LIMIT_ERROR_MPS for e in edges):
            agg.excused_edge += 3
            continue
        for bogie in range(3):
            pair = (2 * bogie, 2 * bogie + 1)
            if any(
                fo.ready[j] and abs(fo.creep[j] - fo.threshold) <= cb[j] + fixed.THRESHOLD_ERROR
                for j in pair
            ):
                agg.excused_threshold += 1
                continue
            mode = fo.modes[bogie]
            agg.decisions += 1
            agg.releases += mode == 3
            assert d["bogie_state"][bogie] == mode, (ctx, bogie)
            assert d["no"][bogie] == NO_CMD_OF_STATE[mode], (ctx, bogie)
            assert d["nc"][bogie] == NC_CMD_OF_STATE[mode], (ctx, bogie)
    return agg


AGREEMENT: dict[str, Agreement] = {}


@pytest.mark.parametrize("name", SCENARIOS)
def test_fixed_matches_float_over_scenario(name: str) -> None:
    r = runs(name)
    agg = compare_with_float(r)
    AGREEMENT[name] = agg
    assert agg.ticks == len(r.log) == r.paper.ticks
    excused = agg.excused_threshold + agg.excused_edge
    assert agg.decisions > 0
    assert excused <= 0.01 * (agg.decisions + excused), agg
    if r.paper_m["valve_cycles"] != [0, 0, 0]:
        assert agg.releases > 0, "releases happened but none was compared"


# --- no plant truth ------------------------------------------------------------------------
class ReadingsOnly:
    """The three reading lists of an EncoderBank, copied: nothing else to read."""

    __slots__ = ("pulse_count", "edge_time_us", "sample_time_us")

    def __init__(self, counts: list[int], edges: list[int], samples: list[int]) -> None:
        self.pulse_count = list(counts)
        self.edge_time_us = list(edges)
        self.sample_time_us = list(samples)


class Guarded:
    """Hands PaperController only ReadingsOnly copies; records them."""

    def __init__(self, pc: PaperController) -> None:
        self.pc = pc
        self.readings: list[ReadingsOnly] = []

    def tick(self, k: int, encoders: Any, no_cmd: list[int], nc_cmd: list[int]) -> None:
        r = ReadingsOnly(encoders.pulse_count, encoders.edge_time_us, encoders.sample_time_us)
        self.readings.append(r)
        self.pc.tick(k, r, no_cmd, nc_cmd)  # type: ignore[arg-type]


def test_no_plant_truth_reaches_the_controller() -> None:
    name = "paper-degraded-loaded"
    ref = runs(name)
    sc = load_scenario(name)
    pc = PaperController.from_scenario(sc)
    pc.log = []
    guard = Guarded(pc)
    res = run(load_params(sc.wagon), sc, guard)  # type: ignore[arg-type]
    # Only the three lists were there to read, and they were enough for the same run.
    assert pc.log == ref.log
    assert res.series.stopping_distance_m == ref.paper.series.stopping_distance_m
    # Open loop, no plant anywhere: the recorded readings alone give the same commands.
    pc2 = PaperController.from_scenario(sc)
    pc2.log = []
    no, nc = [0] * 3, [0] * 3
    for k, r in enumerate(guard.readings):
        pc2.tick(k, r, no, nc)  # type: ignore[arg-type]
    assert pc2.log == ref.log


# --- valve latency -------------------------------------------------------------------------
@pytest.mark.parametrize("latency_s, steps", [(0.05, 5), (0.0, 0)])
def test_valve_latency_honoured(
    monkeypatch: pytest.MonkeyPatch, latency_s: float, steps: int
) -> None:
    calls: list[tuple[int, tuple[int, ...], tuple[int, ...]]] = []

    class RecordingPlant(Plant):
        def set_valves(self, no_cmd: list[int], nc_cmd: list[int]) -> None:
            calls.append((self.n, tuple(no_cmd), tuple(nc_cmd)))
            super().set_valves(no_cmd, nc_cmd)

    monkeypatch.setattr(hil.offline, "Plant", RecordingPlant)
    sc = load_scenario("paper-degraded-loaded", valve_latency_s=latency_s)
    assert sc.run.time_step_s == 0.01  # 10 steps a tick
    pc = PaperController.from_scenario(sc)
    pc.log = []
    res = run(load_params(sc.wagon), sc, pc)
    commands = [(tuple(row[25:28]), tuple(row[28:31])) for row in pc.log]
    changes = sum(1 for a, b in zip(commands, commands[1:], strict=False) if a != b)
    assert changes >= 10, "too few command changes to see the timing"
    n_end = res.plant.n
    # Each tick's command is applied once, exactly `steps` steps after its tick.
    want = [
        (10 * k + steps, no, nc) for k, (no, nc) in enumerate(commands) if 10 * k + steps < n_end
    ]
    assert calls == want
    # The recorded valve state during each step is the latest command due by then.
    s = res.series
    for i in range(1, len(s.t)):
        n_step = int(round(s.t[i] / 0.01)) - 1  # the step that row i ends
        k = (n_step - steps) // 10
        expect = commands[k] if k >= 0 else ((0, 0, 0), (0, 0, 0))
        got = (tuple(int(x) for x in s.no_cmd[i]), tuple(int(x) for x in s.nc_cmd[i]))
        assert got == expect, (latency_s, s.t[i])

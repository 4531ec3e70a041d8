"""The C core (ctypes) against the Python core in closed loop: the plant braked by the
Python core's commands, the C core stepped on the very same inputs, every output and
every field of the changing state equal after every tick.  The cases reach what
drawn inputs seldom do: the rail coming back after a low stretch, v_est's bound with
two bogies at the full application beside one that modulates, the release
pulses watched while they turn a wheel (firmware/adaptive.py), and, on a calibration
that sets them, valve pulses shorter than the tick (the plant's valve driver ends
them)."""

from __future__ import annotations

import dataclasses

import pytest
from port_build import ensure_port_built
from test_port_property import compare

from firmware.adaptive import TRUST_TICKS, at_full_application
from firmware.calibration import load_calibration
from firmware.state import CoreOutputs

PULSES = {"step_pulse_ms": 30, "quick_pulse_ms": 20, "break_pulse_ms": 30}


@pytest.fixture(scope="module", autouse=True)
def _built() -> None:
    ensure_port_built()


def _run_both(speed_kmh: str, load: str, adhesion: str, pulses: bool = False) -> set[str]:
    """Both cores on one matrix case (the default calibration, with PULSES if
    ``pulses``); what the run reached."""
    from firmware.c_core import CCore
    from hil.matrix.build import build_case
    from hil.matrix.cases import Case
    from hil.offline import run
    from hil.paper_controller import core_controller

    sc, params = build_case(
        Case(speed_kmh, load, adhesion, "0", "0", "emergency:P", "1", "0.01"), "test"
    )
    cal = dataclasses.replace(load_calibration(), **PULSES) if pulses else None
    ctl = core_controller("adaptive", sc, cal)
    board = ctl.board
    cc = CCore(board.state)
    out_c = CoreOutputs()
    inner = ctl.tick
    seen: set[str] = set()
    ticks = [0]

    def tick(k: int, enc: object, no: list[int], nc: list[int]) -> None:
        inner(k, enc, no, nc)  # type: ignore[arg-type]
        cc.step(board.inputs, out_c)
        compare(k, board.state, board.outputs, out_c, cc.vars_of())
        st = board.state
        ticks[0] += 1
        if any(st.rail_back):
            seen.add("rail_back")
        if any(board.outputs.pulse_ms):
            seen.add("pulsed")
        if any(st.mod_active) and sum(at_full_application(st, b) for b in range(3)) >= 2:
            seen.add("two_at_full")
        trusted = st.factors_learned or st.learn_ticks >= TRUST_TICKS
        margin = st.learned_margin if trusted else st.band_margin
        creep = board.outputs.creep
        for b in range(3):
            over = max(creep[2 * b], creep[2 * b + 1]) > st.target[b] + margin
            if over and board.outputs.bogie_state[b] == 2 and st.step_count[b] > st.reapply_hold:
                seen.add("watched_on")  # a hold over the limit past the pulse's watch

    ctl.tick = tick  # type: ignore[method-assign]
    res = run(params, sc, ctl)
    assert res.series.stopped and ticks[0] > 100
    return seen


def test_closed_loop_patch_and_recovery_c_equals_python() -> None:
    seen = _run_both("100", "loaded", "patch@100+50") | _run_both("60", "empty", "recovery@150")
    assert {"rail_back", "two_at_full"} <= seen, seen


def test_closed_loop_uniform_low_rail_c_equals_python() -> None:
    seen = _run_both("100", "empty", "degraded*0.5")
    assert "watched_on" in seen, seen


def test_closed_loop_valve_pulses_c_equals_python() -> None:
    seen = _run_both("100", "loaded", "patch@100+50", pulses=True)
    seen |= _run_both("100", "empty", "degraded*0.5", pulses=True)
    assert "pulsed" in seen, seen

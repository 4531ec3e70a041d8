"""The fault campaign's judge on hand-made runs: every criterion must be able to say no.

Each test writes a fault run's two buses tick by tick (``trace.log``, the plant's, and
``trace_fw.log``, the firmware's, as candump -L lines), with the gateway's work done
by hand (a frame dropped, a reading frozen, a firmware gone quiet), the plant's truth
frames with the applied valves, and the metrics the HIL runner would write. The judge
then gives its row: each run breaks exactly one criterion (or none), so each test
shows that criterion failing alone.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from can_dbc import Codec
from firmware.calibration import load_calibration
from firmware.faults import INPUT_INVALID, NOT_READY, WHEEL_INVALID_0, WHEEL_STALE
from hil import campaign
from hil.campaign import Baseline, judge, longest_out_of_fill_s

TS0 = 1_800_000_000.0  # recorder clock at tick 0 [s]
N_BOGIES = 3
BASE = Baseline(off_m=1000.0, fault_free_m=800.0)
SAFETY_S = load_calibration().safety_timer_s

Valves = tuple[tuple[int, int, int], tuple[int, int, int]]
FILL: Valves = ((0, 0, 0), (0, 0, 0))
HOLD_BOGIE_2: Valves = ((0, 1, 0), (0, 0, 0))


@dataclass
class HandRun:
    """A fault run written by hand. Per tick k the plant latches the six readings,
    sends them and Sync(k); the firmware answers with ValveCommand, WspStatus and
    WspCreep; the plant then sends its truth frames with the applied valves; the
    gateway copies each frame to the other bus 0.2 ms later unless told otherwise."""

    ticks: int = 80
    status_faults: dict[int, int] = field(default_factory=dict)  # tick -> WspStatus bits
    applied: Callable[[int], Valves] = lambda k: FILL  # applied valves in the truth frames
    dropped_to_fw: set[tuple[int, int]] = field(default_factory=set)  # (tick, wheelset)
    frozen_wheel: tuple[int, int] | None = None  # (wheelset, from tick): latch frozen
    silent_fw: range = range(0)  # ticks the firmware sends nothing (killed)
    stopped: bool = True
    # PlantTruthValves' longest stretches out of fill per bogie at tick k [s] (None:
    # a plant that sends no such frame; the judge falls back on the sampled bits)
    longest: Callable[[int], tuple[float, float, float]] | None = None
    plant: list[str] = field(default_factory=list)
    fw: list[str] = field(default_factory=list)

    @staticmethod
    def _line(ts: float, channel: str, aid: int, data: bytes) -> str:
        return f"({ts:.6f}) {channel} {aid:03X}#{data.hex().upper()}"

    def _both(self, ts: float, aid: int, data: bytes, on_plant: bool, reach: bool) -> None:
        src, dst = (self.plant, self.fw) if on_plant else (self.fw, self.plant)
        src.append(self._line(ts, "vcan0" if on_plant else "vcan1", aid, data))
        if reach:
            dst.append(self._line(ts + 0.0002, "vcan1" if on_plant else "vcan0", aid, data))

    def write(self, run_dir: Path) -> Path:
        pc, fc = Codec(), Codec()  # one codec per sending node (alive counters)
        frozen: dict[str, int] = {}
        for k in range(self.ticks):
            ts = TS0 + 0.1 * k
            for j in range(6):
                reading = {
                    "PulseCount": (90 * k + 100 * j) & 0xFFF,
                    "EdgeTime": (100_000 * k + 97_000) & 0xFFFFF,
                    "SampleTime": (100_000 * k + 99_000) & 0xFFFFF,
                }
                if self.frozen_wheel is not None and j == self.frozen_wheel[0]:
                    if k >= self.frozen_wheel[1]:
                        reading = frozen
                    else:
                        frozen = reading
                name = f"EncoderReading{j + 1}"
                msg = pc.make_message(name, reading, scaling=False)
                self._both(ts + 0.001 * j, msg.arbitration_id, bytes(msg.data), True,
                           (k, j) not in self.dropped_to_fw)  # fmt: skip
            sync = pc.make_message("Sync", {"Tick": k, "SimTime": 100 * k})
            self._both(ts + 0.01, sync.arbitration_id, bytes(sync.data), True, True)
            no, nc = self.applied(k)
            if k not in self.silent_fw:
                valves = {f"N{c}{b + 1}": v[b] for c, v in (("O", no), ("C", nc)) for b in range(3)}
                valves |= {f"Pulse{b + 1}": 0 for b in range(3)}
                faults = self.status_faults.get(k, NOT_READY if k == 0 else 0)
                for name, sig in (
                    ("ValveCommand", {**valves, "Tick": k}),
                    ("WspStatus", {"VEst": 20_000, "Faults": faults, "Tick": k,
                                   "Mode1": 1, "Mode2": 1, "Mode3": 1}),
                    ("WspCreep", {f"Creep{j + 1}": 0 for j in range(6)}),
                ):  # fmt: skip
                    m = fc.make_message(name, sig, scaling=False)
                    self._both(ts + 0.02, m.arbitration_id, bytes(m.data), False, True)
            reservoir = {"AuxResPressure1": 4000, "AuxResPressure2": 4000, "AirConsumed": 0,
                         "Stopped": 0}  # fmt: skip
            for b in range(N_BOGIES):
                reservoir[f"AppliedNO{b + 1}"] = no[b]
                reservoir[f"AppliedNC{b + 1}"] = nc[b]
            for name, sig in (
                ("PlantTruthMotion", {"SimTime": 100 * k, "VehicleSpeed": 20_000,
                                      "Distance": 4 * k}),
                ("PlantTruthPressure", {"BcPressure1": 3000, "BcPressure2": 3000,
                                        "BcPressure3": 3000, "MbpPressure": 0}),
                ("PlantTruthReservoir", reservoir),
                ("PlantTruthWheels1", {f"WheelSpeed{j + 1}": 20_000 for j in range(4)}),
                ("PlantTruthWheels2", {"WheelSpeed5": 20_000, "WheelSpeed6": 20_000}),
                *(() if self.longest is None else (("PlantTruthValves", {
                    f"LongestOutOfFill{b + 1}": round(x * 100)
                    for b, x in enumerate(self.longest(k))}),)),
            ):  # fmt: skip
                m = pc.make_message(name, sig, scaling=False)
                self.plant.append(self._line(ts + 0.03, "vcan0", m.arbitration_id, bytes(m.data)))
        if self.stopped:
            stop = pc.make_message("PlantTruthStop", {"StopDistance": 900.0, "StopTime": 8.0,
                                                      "BrakeTime": 1.0})  # fmt: skip
            self.plant.append(self._line(TS0 + 0.1 * self.ticks, "vcan0", stop.arbitration_id,
                                         bytes(stop.data)))  # fmt: skip
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "trace.log").write_text("\n".join(self.plant) + "\n")
        (run_dir / "trace_fw.log").write_text("\n".join(self.fw) + "\n")
        return run_dir


def metrics(**over: Any) -> dict[str, Any]:
    """What hil_run writes for a clean run that stopped at 900 m (0.9 x the off run)."""
    m: dict[str, Any] = {
        "scenario": "hand-made",
        "stopped": True,
        "stopping_distance_m": 900.0,
        "firmware_exit": 0,
        "plant_exit": 0,
        "gateway_exit": 0,
        "firmware_exits": [0],
    }
    m.update(over)
    return m


def loss_run(reaction_tick: int | None) -> HandRun:
    """Encoder 3's reading for tick 20 is dropped on its way to the firmware (it was
    sent after Sync 19: the onset counts in tick 19); the controller flags it at
    ``reaction_tick``. Tick 5 carries an unrelated bit, before the onset."""
    faults = {5: INPUT_INVALID | WHEEL_INVALID_0}
    if reaction_tick is not None:
        faults[reaction_tick] = INPUT_INVALID | (WHEEL_INVALID_0 << 2)
    return HandRun(status_faults=faults, dropped_to_fw={(20, 2)})


def row(tmp_path: Path, spec: str, run: HandRun, **over: Any) -> dict[str, Any]:
    return judge(spec, run.write(tmp_path / "run"), metrics(**over), BASE)


# --- longest_out_of_fill_s ---------------------------------------------------------------


def test_longest_out_of_fill_counts_the_longest_unbroken_stretch() -> None:
    # 10 Hz samples. Bogie 1: NO energised for samples 2-4 (3 samples) and 10-16 (7).
    # Bogie 2: NC alone energised for samples 0-19 (all 20). Bogie 3: always in fill.
    # Longest stretches: 7 x 0.1 s = 0.7 s, 20 x 0.1 s = 2.0 s, 0.
    t = np.arange(20) * 0.1
    no = np.zeros((20, 3), dtype=int)
    nc = np.zeros((20, 3), dtype=int)
    no[2:5, 0] = 1
    no[10:17, 0] = 1
    nc[:, 1] = 1
    assert longest_out_of_fill_s(no, nc, t) == [0.7, 2.0, 0.0]
    # NO and NC alternating on bogie 3 without a sample in fill is one stretch: 0.6 s.
    no[0:6:2, 2] = 1
    nc[1:6:2, 2] = 1
    assert longest_out_of_fill_s(no, nc, t)[2] == 0.6


# --- each criterion failing alone ------------------------------------------------------------


def test_a_clean_run_passes_every_criterion(tmp_path: Path) -> None:
    r = row(tmp_path, "loss:p=0.1", loss_run(reaction_tick=20))
    assert r["failed"] == [] and r["passed"], r
    # onset: the dropped reading went out after Sync 19; the status of tick 20 flags it
    assert (r["onset_tick"], r["detection_ticks"]) == (19, 1)
    assert "dropped 0x103" in r["onset_by"] and "WHEEL_INVALID_3" in r["detected_by"]


def test_valves_out_of_fill_longer_than_the_safety_timer_fail(tmp_path: Path) -> None:
    # Bogie 2 held (NO energised) from tick 10 for safety_timer + 1 s: 60 samples of
    # 0.1 s = 6.0 s with a 5 s timer, against 5.1 s allowed (the timer and one tick).
    n = round((SAFETY_S + 1.0) / 0.1)
    run = loss_run(reaction_tick=20)
    run.applied = lambda k: HOLD_BOGIE_2 if 10 <= k < 10 + n else FILL
    r = row(tmp_path, "loss:p=0.1", run)
    assert r["longest_out_of_fill_s"] == [0.0, pytest.approx(SAFETY_S + 1.0), 0.0]
    assert r["failed"] == ["safety_timer"] and not r["passed"]


def test_valves_out_of_fill_for_the_safety_timer_pass(tmp_path: Path) -> None:
    n = round(SAFETY_S / 0.1)  # exactly the timer: allowed
    run = loss_run(reaction_tick=20)
    run.applied = lambda k: HOLD_BOGIE_2 if 10 <= k < 10 + n else FILL
    r = row(tmp_path, "loss:p=0.1", run)
    assert r["longest_out_of_fill_s"][1] == pytest.approx(SAFETY_S) and r["passed"], r


def test_the_plants_own_count_out_of_fill_wins_over_the_sampled_bits(tmp_path: Path) -> None:
    # Every 0.1 s sample shows bogie 2 held for safety_timer + 1 s, but the plant saw
    # it fill between samples (pulses shorter than the truth period): its own count
    # says the longest stretch was 0.3 s, and that is what the judge takes.
    n = round((SAFETY_S + 1.0) / 0.1)
    run = loss_run(reaction_tick=20)
    run.applied = lambda k: HOLD_BOGIE_2 if 10 <= k < 10 + n else FILL
    run.longest = lambda k: (0.0, 0.3 if k >= 13 else 0.0, 0.0)
    r = row(tmp_path, "loss:p=0.1", run)
    assert r["longest_out_of_fill_s"] == [0.0, 0.3, 0.0] and r["passed"], r


@pytest.mark.parametrize("over_s, ok", [(0.1, True), (0.2, False)])
def test_the_plants_count_is_held_to_the_safety_timer_and_one_tick(
    tmp_path: Path, over_s: float, ok: bool
) -> None:
    # Samples show fill throughout; the plant counted a stretch of timer + over_s on
    # bogie 3 (a lost command stretches a hold by one 0.1 s tick: allowed, two not).
    run = loss_run(reaction_tick=20)
    run.longest = lambda k: (0.0, 0.0, SAFETY_S + over_s if k >= 70 else 1.0)
    r = row(tmp_path, "loss:p=0.1", run)
    assert r["longest_out_of_fill_s"][2] == pytest.approx(SAFETY_S + over_s)
    assert r["failed"] == ([] if ok else ["safety_timer"]), r


@pytest.mark.parametrize("ratio, ok", [(1.04, True), (1.06, False)])
def test_a_stop_longer_than_1_05_times_wsp_off_fails(
    tmp_path: Path, ratio: float, ok: bool
) -> None:
    r = row(tmp_path, "loss:p=0.1", loss_run(reaction_tick=20),
            stopping_distance_m=ratio * BASE.off_m)  # fmt: skip
    assert r["failed"] == ([] if ok else ["distance"]), r
    assert r["vs_off"] == pytest.approx(ratio - 1.0)


@pytest.mark.parametrize(
    "reaction_tick, ticks, ok", [(21, 2, True), (22, 3, False), (None, None, False)]
)
def test_a_late_or_missing_detection_fails(
    tmp_path: Path, reaction_tick: int | None, ticks: int | None, ok: bool
) -> None:
    r = row(tmp_path, "loss:p=0.1", loss_run(reaction_tick))
    assert r["onset_tick"] == 19 and r["detection_ticks"] == ticks
    assert r["failed"] == ([] if ok else ["detection"]), r


def test_a_fault_that_never_shows_on_the_bus_is_not_detected(tmp_path: Path) -> None:
    # A loss fault whose gateway changed nothing: no onset, no detection, a failed row
    # (the run did not test the fault), however many bits the controller raised.
    run = HandRun(status_faults={30: INPUT_INVALID | WHEEL_INVALID_0})
    r = row(tmp_path, "loss:p=0.1", run)
    assert r["onset_tick"] is None and r["failed"] == ["detection"], r


def test_a_frozen_encoder_is_timed_from_its_first_repeated_reading(tmp_path: Path) -> None:
    # Wheelset 2's latch frozen from tick 30 (the reading of tick 29 repeats, sent
    # after Sync 29); the controller flags it stale at tick 31, then at tick 33.
    for flagged, ticks, ok in ((31, 2, True), (33, 4, False)):
        run = HandRun(frozen_wheel=(1, 30),
                      status_faults={flagged: WHEEL_STALE | (WHEEL_INVALID_0 << 1)})  # fmt: skip
        r = judge("stuck:wheel=2,at=3", run.write(tmp_path / f"s{flagged}"), metrics(), BASE)
        assert (r["onset_tick"], r["detection_ticks"]) == (29, ticks), r
        assert r["failed"] == ([] if ok else ["detection"]), r


def test_a_crashed_process_fails(tmp_path: Path) -> None:
    for key in ("firmware_exit", "plant_exit", "gateway_exit"):
        r = judge("loss:p=0.1", loss_run(20).write(tmp_path / key), metrics(**{key: 1}), BASE)
        assert r["failed"] == ["processes"] and not r["controller_stayed_up"], key


def test_a_safe_state_never_reached_fails(tmp_path: Path) -> None:
    # No stop frame and the HIL metrics say the wagon did not stop.
    run = loss_run(20)
    run.stopped = False
    r = row(tmp_path, "loss:p=0.1", run, stopped=False, stopping_distance_m=None)
    assert "safe_state" in r["failed"] and not r["safe_state_reached"]
    # Stopped, but a valve pair still energised at the end (bogie 2 held over the
    # last 3 ticks, well within the safety timer).
    run = loss_run(20)
    run.applied = lambda k: HOLD_BOGIE_2 if k >= 77 else FILL
    r = judge("loss:p=0.1", run.write(tmp_path / "held"), metrics(), BASE)
    assert r["failed"] == ["safe_state"], r


def _kill_run(fallback_tick: int | None) -> HandRun:
    """Firmware killed after answering tick 39 (restart answers from tick 50); bogie 2
    held up to the kill, then the valve drivers fall back at ``fallback_tick``."""

    def applied(k: int) -> Valves:
        if k < 40 or fallback_tick is None or k < fallback_tick:
            return HOLD_BOGIE_2 if 30 <= k < 50 else FILL
        return FILL

    return HandRun(silent_fw=range(40, 50), applied=applied)


@pytest.mark.parametrize(
    "fallback_tick, ticks, ok", [(42, 2, True), (43, 3, False), (None, None, False)]
)
def test_a_kill_is_timed_from_the_first_unanswered_sync_to_the_fallback(
    tmp_path: Path, fallback_tick: int | None, ticks: int | None, ok: bool
) -> None:
    r = row(tmp_path, "kill:at=4,restart=1.0", _kill_run(fallback_tick), firmware_exits=[-9, 0])
    assert r["onset_tick"] == 40 and r["detection_ticks"] == ticks, r
    assert r["failed"] == ([] if ok else ["detection"]), r


def test_a_kill_without_the_restarted_firmware_fails(tmp_path: Path) -> None:
    r = row(tmp_path, "kill:at=4,restart=1.0", _kill_run(42), firmware_exits=[-9])
    assert r["failed"] == ["processes"], r


def test_an_invisible_fault_says_so_and_is_not_held_to_detection(tmp_path: Path) -> None:
    r = row(tmp_path, "radius:wheel=1,scale=0.97", HandRun())
    assert not r["visible_on_bus"] and r["detection_ticks"] is None
    assert "invisible to the controller" in r["detection_note"] and r["passed"], r
    table = campaign.markdown([r], {"passed": 1, "runs": 1, "safety_timer_s": SAFETY_S})
    assert "invisible to the controller" in table


def test_a_missing_firmware_side_trace_fails_a_visible_fault(tmp_path: Path) -> None:
    run_dir = loss_run(20).write(tmp_path / "run")
    (run_dir / "trace_fw.log").unlink()
    r = judge("loss:p=0.1", run_dir, metrics(), BASE)
    assert r["failed"] == ["detection"] and "trace_fw.log" in r["detection_note"], r


def test_the_table_names_the_failed_criteria_and_their_evidence(tmp_path: Path) -> None:
    r = row(tmp_path, "loss:p=0.1", loss_run(22), firmware_exit=1)
    table = campaign.markdown([r], {"passed": 0, "runs": 1, "safety_timer_s": SAFETY_S})
    assert "NO: detection, processes" in table
    for name in campaign.CRITERIA:
        assert f"**{name}**" in table
    assert "3 (WspStatus INPUT_INVALID+WHEEL_INVALID_3)" in table


# --- `wsp faults` exit status ------------------------------------------------------------------


def _failing_rows(tmp_path: Path) -> list[dict[str, Any]]:
    return [
        row(tmp_path, "loss:p=0.1", loss_run(20)),
        judge("loss:p=0.1", loss_run(22).write(tmp_path / "late"), metrics(), BASE),
    ]


def test_wsp_faults_exits_non_zero_when_a_row_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from hil.cli import faults as cli

    rows = _failing_rows(tmp_path)

    def fake_campaign(out: Path, *args: Any, **kwargs: Any) -> list[dict[str, Any]]:
        out.mkdir(parents=True, exist_ok=True)
        summary = {"passed": 1, "runs": 2, "safety_timer_s": SAFETY_S}
        (out / "faults.md").write_text(campaign.markdown(rows, summary))
        return rows

    monkeypatch.setattr(campaign, "run_campaign", fake_campaign)
    args = argparse.Namespace(
        out=tmp_path / "out", reduced=True, scenario=None, fault=None, uml=False,
        interface="virtual", channel="a", fault_channel="b", timeout=10.0, controller="adaptive",
    )  # fmt: skip
    assert cli.main(args) == 1
    rows.pop()
    assert cli.main(args) == 0
    assert "NO: detection" in capsys.readouterr().out


def test_wsp_faults_in_the_guest_exits_non_zero_when_a_row_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import hil.uml
    from hil.cli import faults as cli

    rows = _failing_rows(tmp_path)
    out = tmp_path / "out"

    def fake_guest(argv: list[str], **kwargs: Any) -> int:
        summary = {"runs": len(rows), "passed": sum(r["passed"] for r in rows),
                   "safety_timer_s": SAFETY_S, "rows": rows}  # fmt: skip
        (out / "faults.json").write_text(json.dumps(summary))
        (out / "faults.md").write_text(campaign.markdown(rows, summary))
        return 0  # the guest's own status is not what decides

    monkeypatch.setattr(hil.uml, "run_in_guest", fake_guest)
    args = argparse.Namespace(
        out=out, reduced=True, scenario=None, fault=None, uml=True,
        interface="socketcan", channel="vcan0", fault_channel="vcan1", timeout=10.0,
        controller="adaptive",
    )  # fmt: skip
    assert cli.main(args) == 1
    rows.pop()
    assert cli.main(args) == 0

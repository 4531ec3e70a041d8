"""Fault injection: the SPEC grammar, the gateway, the plant's encoder faults and valve
fallback, and the reduced fault campaign over real processes in one UML guest.

The campaign test boots one guest and runs every fault of ``hil.campaign.
REDUCED_FAULTS`` on paper-degraded-loaded (2 to 7 minutes, with the load); it fails, never skips,
when no vcan can be had. The full matrix is `make faults`.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import can
import pytest

from can_dbc import Codec
from hil import campaign
from hil.faults import FaultSpecError, parse_fault, parse_spec, plant_args
from hil.gateway import FloodGenerator, Gateway
from plant_sim.params import load_params
from plant_sim.plant import Plant
from plant_sim.process import EncoderFault, EncoderFaultError, PlantNode
from plant_sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


# --- grammar -------------------------------------------------------------------------------


def test_every_fault_of_the_campaign_parses() -> None:
    for spec in campaign.FULL_FAULTS + campaign.REDUCED_FAULTS:
        f = parse_spec(spec).faults[0]
        assert f.kind == spec.split(":")[0]
    f = parse_fault("loss:p=0.2,dir=fw")
    assert f.params == {"p": 0.2} and f.direction == "fw"
    fs = parse_spec("dead:wheel=4,at=3+kill:at=4,restart=1.0+crc:p=0.1")
    assert [x.kind for x in fs.gateway] == ["crc"]
    assert fs.plant[0].wheel == 3 and fs.kill is not None and fs.kill.get("restart") == 1.0
    assert plant_args(fs) == ["--encoder-fault", "dead:wheel=4,at=3"]


@pytest.mark.parametrize(
    "spec, words",
    [
        ("", "empty"),
        ("lose:p=0.2", "unknown fault kind"),
        ("loss", "missing p"),
        ("loss:p=1.5", "out of range"),
        ("loss:p=abc", "not a number"),
        ("loss:q=0.1", "unknown key 'q'"),
        ("loss:p", "not key=value"),
        ("dead:wheel=7,at=3", "out of range"),
        ("dead:wheel=2.5,at=3", "integer"),
        ("stuck:wheel=2", "missing at"),
        ("loss:p=0.1,p=0.2", "twice"),
        ("loss:p=0.1,dir=up", "dir must be"),
        ("kill:at=1+kill:at=2", "at most one kill"),
        ("dead:wheel=1,at=1+stuck:wheel=1,at=2", "one encoder fault"),
        ("delay:ms=inf", "finite"),
    ],
)
def test_bad_specs_say_what_is_wrong(spec: str, words: str) -> None:
    with pytest.raises(FaultSpecError, match=words):
        parse_spec(spec)


def test_windows() -> None:
    b = parse_fault("burst:start=3,len=0.5,every=2")
    assert [b.active(t) for t in (2.9, 3.0, 3.4, 3.6, 5.1, 5.6)] == [
        False, True, True, False, True, False,
    ]  # fmt: skip
    s = parse_fault("silence:at=4,len=1")
    assert not s.active(3.99) and s.active(4.0) and s.active(4.99) and not s.active(5.0)
    assert parse_fault("loss:p=0.2").active(0.0) and parse_fault("loss:p=0.2").active(1e4)


def test_cli_rejects_a_bad_spec_with_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from hil.cli import main

    rc = main(["hil", "--scenario", "paper-degraded-loaded", "--out", str(tmp_path / "x"),
               "--fault", "loss:p=2"])  # fmt: skip
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("error: fault 'loss': p=2 out of range") and err.count("\n") == 1


# --- gateway, in process, over python-can's virtual bus -------------------------------------


class _Bus:
    """A minimal bus that records what is sent to it."""

    def __init__(self) -> None:
        self.sent: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)


def _gateway(spec: str) -> tuple[Gateway, _Bus, _Bus, Codec]:
    plant, fw = _Bus(), _Bus()
    gw = Gateway(plant, fw, parse_spec(spec), seed=3)  # type: ignore[arg-type]
    return gw, plant, fw, Codec()


def _sync(codec: Codec, k: int) -> can.Message:
    return codec.make_message("Sync", {"Tick": k, "SimTime": k * 100})


VALVES = {f"N{c}{b}": 0 for c in "OC" for b in (1, 2, 3)} | {f"Pulse{b}": 0 for b in (1, 2, 3)}


def _enc(codec: Codec, j: int = 0, counter: int = 0) -> can.Message:
    return codec.make_message(
        f"EncoderReading{j + 1}", {"PulseCount": 1, "EdgeTime": 2, "SampleTime": 3},
        scaling=False, counter=counter,
    )  # fmt: skip


def test_gateway_loss_drops_e2e_frames_only() -> None:
    gw, plant, fw, codec = _gateway("loss:p=0.5")
    for k in range(400):
        gw.process(_sync(codec, k), to_fw=True)
        gw.process(_enc(codec, k % 6, k % 16), to_fw=True)
    syncs = [m for m in fw.sent if m.arbitration_id == 16]
    assert len(syncs) == 400  # the rig's clock is never touched
    assert 120 < len(fw.sent) - 400 < 280 and gw.stats["dropped"] == 800 - len(fw.sent)


def test_gateway_burst_silence_dup_crc() -> None:
    gw, plant, fw, codec = _gateway("silence:at=4,len=1")
    for k in range(100):
        gw.process(_sync(codec, k), to_fw=True)
        gw.process(_enc(codec), to_fw=True)
        cmd = codec.make_message("ValveCommand", {**VALVES, "Tick": k}, counter=k % 16)
        gw.process(cmd, to_fw=False)
    assert len(plant.sent) == 90 and len(fw.sent) == 100 + 90  # Syncs pass
    gw, plant, fw, codec = _gateway("dup:p=1.0")
    gw.process(_enc(codec), to_fw=True)
    assert len(fw.sent) == 2 and fw.sent[0] is fw.sent[1]
    gw, plant, fw, codec = _gateway("crc:p=1.0,dir=fw")
    msg = _enc(codec)
    gw.process(msg, to_fw=True)
    assert fw.sent[0].data[0] != msg.data[0] and fw.sent[0].data[1:] == msg.data[1:]
    from can_dbc import CrcError

    with pytest.raises(CrcError):
        codec.decode_message(fw.sent[0])
    v = codec.make_message("ValveCommand", {**VALVES, "Tick": 1})
    gw.process(v, to_fw=False)
    assert plant.sent == [v]  # dir=fw: the other way is untouched


def test_gateway_delay_keeps_order_and_releases_later() -> None:
    gw, plant, fw, codec = _gateway("delay:ms=30")
    gw.process(_sync(codec, 1), to_fw=True)
    gw.process(_enc(codec), to_fw=True)
    assert fw.sent == [] and len(gw.queue) == 2
    import time

    time.sleep(0.04)
    gw.release_due()
    assert [m.arbitration_id for m in fw.sent] == [16, 257]


def test_flood_generator_makes_every_kind_and_nothing_valid() -> None:
    import random

    from can_dbc import FrameError

    codec = Codec()
    flood = FloodGenerator(codec, random.Random(5))
    enc_ids = set(flood.encoder_ids)
    for _ in range(5000):
        m = flood.frame()
        if m.arbitration_id in enc_ids and not m.is_extended_id and not m.is_error_frame:
            with pytest.raises(FrameError):
                codec.decode_message(m)
    assert all(n > 500 for n in flood.counts.values())


# --- plant side: encoder faults and the valve drivers' fallback ------------------------------


def _plant() -> Plant:
    sc = load_scenario("paper-degraded-loaded")
    return Plant(load_params(sc.wagon), sc)


def test_encoder_faults_stuck_dead_radius() -> None:
    p = _plant()
    stuck = EncoderFault("stuck:wheel=2,at=0.5")
    dead = EncoderFault("dead:wheel=3,at=0.5")
    radius = EncoderFault("radius:wheel=1,scale=0.97")
    radius.attach(p)
    readings = []
    while p.t < 1.0 - 1e-9:
        p.step()
        e = p.encoders
        readings.append(
            (p.t, stuck.reading(p.t, e.pulse_count[1], e.edge_time_us[1], e.sample_time_us[1]),
             dead.reading(p.t, e.pulse_count[2], e.edge_time_us[2], e.sample_time_us[2]),
             e.pulses[0], e.pulses[3])
        )  # fmt: skip
    late = [r for r in readings if r[0] >= 0.5]
    assert len({r[1] for r in late}) == 1  # the whole latch frozen
    assert len({r[2][:2] for r in late}) == 1 and len({r[2][2] for r in late}) > 10
    assert math.isclose(readings[-1][3] / readings[-1][4], 0.97, rel_tol=0.01)
    with pytest.raises(EncoderFaultError):
        EncoderFault("dead:wheel=9,at=1")
    with pytest.raises(EncoderFaultError):
        EncoderFault("warp:wheel=1")


def test_valve_drivers_fall_back_within_two_ticks_of_the_last_command() -> None:
    p = _plant()
    node = PlantNode(_Bus(), p, fallback_s=0.2)  # type: ignore[arg-type]
    while p.n < 300:
        if p.n % node.n_tick == 0 and p.n < 200:
            node._accept([1, 1, 1], [1, 1, 1])
        node._advance()
        if p.n <= 200 + node.driver.n_latency:
            continue
        if p.n - 190 > 20:  # last command at n = 190: 0.2 s (2 ticks) later, fill
            assert p.w_no == [0, 0, 0] and p.w_nc == [0, 0, 0], p.n
    assert node.fallbacks == 1 and node.fallback_times_s == [pytest.approx(2.1, abs=0.011)]
    assert node.fallback_after_s == [pytest.approx(0.2)]


def test_plant_rejects_a_bad_encoder_fault_argument(capsys: pytest.CaptureFixture[str]) -> None:
    from plant_sim.process import main

    rc = main(["--scenario", "paper-degraded-loaded", "--interface", "virtual",
               "--channel", "x", "--encoder-fault", "dead:wheel=0,at=1"])  # fmt: skip
    assert rc == 2 and "wheel must be 1..6" in capsys.readouterr().err


# --- the reduced campaign, real processes in one UML guest ---------------------------------


def test_reduced_campaign_in_one_guest(tmp_path: Path) -> None:
    from hil.uml import run_in_guest

    out = tmp_path / "faults"
    argv = [sys.executable, "-m", "hil.cli", "faults", "--reduced", "--out", str(out)]
    rc = run_in_guest(argv, cwd=str(ROOT), timeout_s=900, log_path=str(tmp_path / "guest.log"))
    log = (tmp_path / "guest.log").read_text() if (tmp_path / "guest.log").exists() else ""
    why = f"the campaign wrote no table (status {rc}):\n{log[-3000:]}"
    assert (out / "faults.json").exists(), why
    summary = json.loads((out / "faults.json").read_text())
    assert (out / "faults.md").read_text().startswith("# WSP fault campaign")
    rows = summary["rows"]
    assert [r["fault"] for r in rows] == list(campaign.REDUCED_FAULTS), log[-2000:]
    for r in rows:
        ctx = json.dumps(r)
        assert r["stopping_distance_m"] <= 1.05 * r["off_distance_m"], ctx
        assert max(r["longest_out_of_fill_s"]) <= summary["safety_timer_s"] + 0.1, ctx
        assert r["controller_stayed_up"] and r["safe_state_reached"], ctx
        if r["visible_on_bus"]:
            # measured on the recorded buses: an onset found there, a reaction after it
            assert r["onset_tick"] is not None and r["onset_by"], ctx
            assert r["detection_ticks"] is not None and 0 <= r["detection_ticks"] <= 2, ctx
        assert r["failed"] == [] and r["passed"], ctx
    assert rc == 0, log[-2000:]
    # The real-process flood: frames reached the firmware and were all rejected.
    flood = next(r for r in rows if r["fault"].startswith("flood"))
    gw = json.loads((Path(flood["run_dir"]) / "gateway_stats.json").read_text())
    fw = json.loads((Path(flood["run_dir"]) / "firmware_stats.json").read_text())
    assert gw["flooded"] > 1000 and sum(fw["rejected"].values()) > 100
    assert os.path.exists(Path(flood["run_dir"]) / "trace_fw.log")

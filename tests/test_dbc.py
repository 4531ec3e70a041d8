"""The DBC itself: it loads strictly, and says what the contract says."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import cantools
import pytest
from cantools.database.can import Database, Message

from can_dbc import DBC_PATH, BogieMode, load_database

README = DBC_PATH.with_name("README.md")
CANTOOLS = Path(sys.executable).with_name("cantools")

# name: (frame id, length in bytes, sender, cycle time in ms)
EXPECTED_MESSAGES = {
    "Sync": (0x010, 6, "PLANT", 100),
    "ValveCommand": (0x020, 5, "WSP_BOARD", 100),
    **{f"EncoderReading{n}": (0x100 + n, 8, "PLANT", 10) for n in range(1, 7)},
    "WspStatus": (0x200, 7, "WSP_BOARD", 100),
    "WspCreep": (0x201, 8, "WSP_BOARD", 100),
    "WspDiag1": (0x202, 8, "WSP_BOARD", 1000),
    "WspDiag2": (0x203, 6, "WSP_BOARD", 1000),
    "PlantTruthMotion": (0x600, 8, "PLANT", 10),
    "PlantTruthPressure": (0x601, 8, "PLANT", 10),
    "PlantTruthReservoir": (0x602, 8, "PLANT", 10),
    "PlantTruthWheels1": (0x603, 8, "PLANT", 10),
    "PlantTruthWheels2": (0x604, 4, "PLANT", 10),
    "PlantTruthStop": (0x605, 8, "PLANT", None),
    "PlantTruthValves": (0x606, 6, "PLANT", 10),
}
PROTECTED = {"ValveCommand", *(f"EncoderReading{n}" for n in range(1, 7))}
TRUTH = [name for name in EXPECTED_MESSAGES if name.startswith("PlantTruth")]


@pytest.fixture(scope="module")
def db() -> Database:
    return load_database()


def attr(message: Message, name: str) -> object:
    assert message.dbc is not None
    a = message.dbc.attributes.get(name)
    if a is None:
        return None
    choices = getattr(a.definition, "choices", None)
    return choices[a.value] if choices and isinstance(a.value, int) else a.value


def test_loads_strictly_with_cantools_directly() -> None:
    db = cantools.database.load_file(str(DBC_PATH), strict=True)
    assert isinstance(db, Database)
    assert {m.name for m in db.messages} == set(EXPECTED_MESSAGES)


def test_strict_loading_would_catch_an_overlap(tmp_path: Path) -> None:
    # Proves the strict load above means something: overlap two encoder signals.
    text = DBC_PATH.read_text(encoding="cp1252")
    broken = text.replace("SG_ PulseCount : 12|12@1+", "SG_ PulseCount : 10|12@1+", 1)
    assert broken != text
    path = tmp_path / "broken.dbc"
    path.write_text(broken, encoding="cp1252")
    with pytest.raises(cantools.database.UnsupportedDatabaseFormatError, match="overlap"):
        cantools.database.load_file(str(path), strict=True)


def test_dbc_is_ascii() -> None:
    DBC_PATH.read_bytes().decode("ascii")


def test_nodes(db: Database) -> None:
    assert [n.name for n in db.nodes] == ["PLANT", "WSP_BOARD", "RECORDER"]
    for node in db.nodes:
        assert node.comment, node.name


@pytest.mark.parametrize("name", list(EXPECTED_MESSAGES))
def test_message_table(db: Database, name: str) -> None:
    frame_id, length, sender, cycle = EXPECTED_MESSAGES[name]
    m = db.get_message_by_name(name)
    assert (m.frame_id, m.length, m.senders, m.cycle_time) == (frame_id, length, [sender], cycle)
    assert attr(m, "GenMsgCycleTime") == cycle
    assert not m.is_extended_frame
    assert not m.is_fd
    assert m.frame_id < 0x800
    assert attr(m, "VFrameFormat") in (None, "StandardCAN")
    assert m.comment, f"{name} has no comment"


def test_cycle_time_attribute_is_declared(db: Database) -> None:
    text = DBC_PATH.read_text(encoding="ascii")
    assert re.search(r'^BA_DEF_ BO_ "GenMsgCycleTime" INT 0 \d+;$', text, re.M)
    assert re.search(r'^BA_DEF_DEF_ "GenMsgCycleTime" 0;$', text, re.M)
    assert re.search(r'^BA_DEF_ BO_ "GenMsgSendType" ENUM "Cyclic","NoMsgSendType";$', text, re.M)
    assert re.search(r'^BA_DEF_DEF_ "GenMsgSendType" "Cyclic";$', text, re.M)
    # every cyclic message has its own explicit cycle time, not the default; an
    # event-sent message (GenMsgSendType = NoMsgSendType, exactly those) has none at all
    for name, (frame_id, _length, _sender, cycle) in EXPECTED_MESSAGES.items():
        m = db.get_message_by_name(name)
        send_type = attr(m, "GenMsgSendType")
        any_cycle = re.search(rf'^BA_ "GenMsgCycleTime" BO_ {frame_id} ', text, re.M)
        if cycle is None:
            assert send_type == "NoMsgSendType", name
            assert m.send_type == "NoMsgSendType", name
            assert any_cycle is None, name
        else:
            assert send_type in (None, "Cyclic"), name
            assert m.send_type == "Cyclic", name
            assert re.search(rf'^BA_ "GenMsgCycleTime" BO_ {frame_id} [1-9]\d*;$', text, re.M)


def test_bus_is_classic_can(db: Database) -> None:
    assert db.dbc is not None
    assert db.dbc.attributes["BusType"].value == "CAN"


def test_priorities(db: Database) -> None:
    ids = {m.name: m.frame_id for m in db.messages}
    ordered = sorted(ids, key=ids.__getitem__)
    assert ordered[:2] == ["Sync", "ValveCommand"]
    encoder_ids = [ids[f"EncoderReading{n}"] for n in range(1, 7)]
    assert max(encoder_ids) < min(ids["WspStatus"], ids["WspCreep"])
    board = ("WspStatus", "WspCreep", "WspDiag1", "WspDiag2")
    assert max(ids[n] for n in board) < min(ids[t] for t in TRUTH)
    # the diagnostics yield to the per-tick status frames
    assert max(ids["WspStatus"], ids["WspCreep"]) < min(ids["WspDiag1"], ids["WspDiag2"])
    assert len(set(ids.values())) == len(ids)


def test_encoder_reading_layout(db: Database) -> None:
    for n in range(1, 7):
        m = db.get_message_by_name(f"EncoderReading{n}")
        layout = [(s.name, s.start, s.length, s.is_signed, s.scale) for s in m.signals]
        assert layout == [
            ("Crc", 0, 8, False, 1),
            ("AliveCounter", 8, 4, False, 1),
            ("PulseCount", 12, 12, False, 1),
            ("EdgeTime", 24, 20, False, 1),
            ("SampleTime", 44, 20, False, 1),
        ]
        assert sum(s.length for s in m.signals) == 64
        assert all(s.byte_order == "little_endian" for s in m.signals)
        units = {s.name: s.unit for s in m.signals}
        assert units["EdgeTime"] == units["SampleTime"] == "us"
        assert units["PulseCount"] == "pulses"
        assert m.receivers == {"WSP_BOARD", "RECORDER"}


def test_valve_command_layout(db: Database) -> None:
    m = db.get_message_by_name("ValveCommand")
    names = [s.name for s in m.signals]
    assert names == [
        "Crc",
        "AliveCounter",
        "NO1",
        "NC1",
        "NO2",
        "NC2",
        "NO3",
        "NC3",
        "Pulse1",
        "Pulse2",
        "Pulse3",
        "Tick",
    ]
    for s in m.signals[2:8]:
        assert (s.length, s.is_signed) == (1, False)
    # A pulse of 10, 20 or 30 ms in 2 bits (0 = the whole tick), below the 100 ms tick.
    for s in m.signals[8:11]:
        assert (s.length, s.is_signed, s.scale, s.offset, s.unit) == (2, False, 10, 0, "ms")
    tick = m.get_signal_by_name("Tick")
    assert (tick.length, tick.is_signed) == (16, False)
    assert "PLANT" in m.receivers


def test_e2e_attributes(db: Database) -> None:
    data_ids = {}
    for m in db.messages:
        profile = attr(m, "E2EProfile")
        if m.name in PROTECTED:
            assert profile == "Profile2"
            crc, counter = m.signals[0], m.signals[1]
            assert (crc.name, crc.start, crc.length) == ("Crc", 0, 8)
            assert (counter.name, counter.start, counter.length) == ("AliveCounter", 8, 4)
            data_id = attr(m, "E2EDataID")
            assert isinstance(data_id, int) and 0 <= data_id <= 0xFF
            data_ids[m.name] = data_id
        else:
            assert profile is None, m.name
            assert "Crc" not in [s.name for s in m.signals]
    assert set(data_ids) == PROTECTED
    assert len(set(data_ids.values())) == len(data_ids), "data ids must be unique"


def test_status_and_creep(db: Database) -> None:
    status = db.get_message_by_name("WspStatus")
    vest = status.get_signal_by_name("VEst")
    assert (vest.scale, vest.unit, vest.length) == (0.001, "m/s", 16)
    for b in (1, 2, 3):
        mode = status.get_signal_by_name(f"Mode{b}")
        assert mode.length == 2
        assert mode.choices is not None
        assert {int(k): str(v) for k, v in mode.choices.items()} == {
            m.value: m.name for m in BogieMode
        }
    assert status.get_signal_by_name("Faults").length == 16
    assert status.get_signal_by_name("Tick").length == 16
    creep = db.get_message_by_name("WspCreep")
    assert [s.name for s in creep.signals] == [f"Creep{n}" for n in range(1, 7)]
    for s in creep.signals:
        assert s.is_signed and s.scale == 0.002 and s.length == 10
        assert s.minimum is not None and s.maximum is not None
        assert s.minimum <= -1.0 and s.maximum >= 1.0  # 1.0 = locked wheel fits


def test_diagnostics_layout(db: Database) -> None:
    """WspDiag1/WspDiag2: six wheel factors at 2**-16 (better than 0.01 %), the status
    bits, one value table each for the NVM result and the logic."""
    d1 = db.get_message_by_name("WspDiag1")
    d2 = db.get_message_by_name("WspDiag2")
    factors = [d1.get_signal_by_name(f"WheelFactor{n}") for n in (1, 2, 3)]
    factors += [d2.get_signal_by_name(f"WheelFactor{n}") for n in (4, 5, 6)]
    for s in factors:
        assert (s.length, s.is_signed, s.byte_order) == (16, False, "little_endian")
        assert s.scale == 2.0**-16 and s.scale < 1e-4  # 0.0015 % per LSB
        low, high = s.offset, s.offset + ((1 << s.length) - 1) * s.scale
        # +-10 % around 1.0 fits: wider than any wheel wear between reprofilings
        assert low <= 0.9 and high >= 1.1
        assert s.minimum == low and s.maximum == pytest.approx(high, abs=1e-12)
    for n in range(1, 7):
        assert d1.get_signal_by_name(f"Learned{n}").length == 1
    nvm = d1.get_signal_by_name("NvmLoad")
    assert nvm.choices is not None and str(nvm.choices[0]) == "LOADED"
    assert len(nvm.choices) == 1 << nvm.length  # every raw value named
    logic = d1.get_signal_by_name("Logic")
    assert logic.choices is not None
    assert {str(v) for v in logic.choices.values()} == {"PAPER", "ADAPTIVE"}
    assert d1.get_signal_by_name("Startup").length == 1
    for m in (d1, d2):
        assert m.receivers == {"RECORDER"}  # the board sends it; no node acts on it


def test_sync(db: Database) -> None:
    m = db.get_message_by_name("Sync")
    assert [(s.name, s.length, s.unit) for s in m.signals] == [
        ("Tick", 16, "tick"),
        ("SimTime", 32, "ms"),
    ]


def physical_max(message: Message, name: str) -> float:
    s = message.get_signal_by_name(name)
    raw_max = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
    return raw_max * s.scale + s.offset


def test_truth_ranges_cover_the_physics(db: Database) -> None:
    motion = db.get_message_by_name("PlantTruthMotion")
    assert physical_max(motion, "Distance") >= 16_000.0
    assert physical_max(motion, "VehicleSpeed") >= 120 / 3.6 * 1.2
    assert physical_max(motion, "SimTime") >= 4 * 3600 * 1000
    pressure = db.get_message_by_name("PlantTruthPressure")
    reservoir = db.get_message_by_name("PlantTruthReservoir")
    for m, names in [
        (pressure, ["BcPressure1", "BcPressure2", "BcPressure3", "MbpPressure"]),
        (reservoir, ["AuxResPressure1", "AuxResPressure2"]),
    ]:
        for name in names:
            s = m.get_signal_by_name(name)
            assert (s.scale, s.unit) == (0.001, "bar")
            assert physical_max(m, name) >= 10.0
            assert s.minimum is not None and s.minimum <= 0.0
    assert physical_max(reservoir, "AirConsumed") >= 10_000.0
    stop = db.get_message_by_name("PlantTruthStop")
    assert physical_max(stop, "StopDistance") >= physical_max(motion, "Distance")
    wheels = [
        (db.get_message_by_name("PlantTruthWheels1"), range(1, 5)),
        (db.get_message_by_name("PlantTruthWheels2"), range(5, 7)),
    ]
    for m, numbers in wheels:
        assert [s.name for s in m.signals] == [f"WheelSpeed{n}" for n in numbers]
        for s in m.signals:
            assert (s.scale, s.unit, s.is_signed) == (0.001, "m/s", False)


def test_truth_reservoir_and_stop_layout(db: Database) -> None:
    reservoir = db.get_message_by_name("PlantTruthReservoir")
    layout = [(s.name, s.start, s.length, s.is_signed, s.scale) for s in reservoir.signals]
    assert layout == [
        ("AuxResPressure1", 0, 16, True, 0.001),
        ("AuxResPressure2", 16, 16, True, 0.001),
        ("AirConsumed", 32, 24, False, 0.01),
        ("Stopped", 56, 1, False, 1),
        ("AppliedNO1", 57, 1, False, 1),
        ("AppliedNC1", 58, 1, False, 1),
        ("AppliedNO2", 59, 1, False, 1),
        ("AppliedNC2", 60, 1, False, 1),
        ("AppliedNO3", 61, 1, False, 1),
        ("AppliedNC3", 62, 1, False, 1),
    ]
    stop = db.get_message_by_name("PlantTruthStop")
    layout = [(s.name, s.start, s.length, s.is_signed, s.scale, s.unit) for s in stop.signals]
    assert layout == [
        ("StopDistance", 0, 24, False, 0.001, "m"),
        ("StopTime", 24, 20, False, 0.001, "s"),
        ("BrakeTime", 44, 20, False, 0.001, "s"),
    ]
    for m in (reservoir, stop):
        assert all(s.byte_order == "little_endian" for s in m.signals), m.name


def test_truth_is_for_the_recorder_only(db: Database) -> None:
    for name in TRUTH:
        m = db.get_message_by_name(name)
        assert m.receivers == {"RECORDER"}, name
        assert "recording only" in (m.comment or "")


def test_every_signal_has_a_comment_and_physical_signals_have_units(db: Database) -> None:
    dimensionless = {"Crc", "AliveCounter", "Faults", "Stopped", "Startup", "NvmLoad", "Logic"}
    flags = ("NO", "NC", "AppliedNO", "AppliedNC", "Mode", "Creep", "Learned", "WheelFactor")
    for m in db.messages:
        for s in m.signals:
            assert s.comment, f"{m.name}.{s.name} has no comment"
            if s.name.startswith(flags) or s.name in dimensionless:
                assert not s.unit, f"{m.name}.{s.name} is unitless"
                continue
            assert s.unit, f"{m.name}.{s.name} has no unit"


def test_pressure_comments_say_gauge_or_absolute(db: Database) -> None:
    for m in db.messages:
        for s in m.signals:
            if s.unit == "bar":
                assert "GAUGE" in (s.comment or "") or "ABSOLUTE" in (s.comment or ""), s.name
    air = db.get_message_by_name("PlantTruthReservoir").get_signal_by_name("AirConsumed")
    assert air.unit == "NL" and "ABSOLUTE" in (air.comment or "")
    assert "ISO 8778" in (air.comment or "") and "auxiliary reservoirs" in (air.comment or "")


def test_cantools_dump_runs_cleanly() -> None:
    result = subprocess.run(
        [str(CANTOOLS), "dump", str(DBC_PATH)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    assert "warning" not in result.stdout.lower()
    for name in EXPECTED_MESSAGES:
        assert f"Name:           {name}\n" in result.stdout


def test_readme_documents_every_id_and_data_id(db: Database) -> None:
    text = README.read_text(encoding="utf-8")
    for m in db.messages:
        row = next((line for line in text.splitlines() if f"| {m.name} " in line), None)
        assert row is not None, f"{m.name} missing from the README id map"
        assert f"0x{m.frame_id:03X}" in row, m.name
        data_id = attr(m, "E2EDataID")
        if data_id is not None:
            assert f"0x{data_id:02X}" in row, m.name


def test_topology_read_from_the_dbc_matches_the_core_and_the_plant() -> None:
    """The DBC's counts are what the core and the plant are sized for, and Sync is 10 Hz."""
    from can_dbc import N_BOGIES, N_WHEELSETS, SYNC_PERIOD_S
    from firmware import state
    from plant_sim.params import BOGIE_OF_WHEELSET

    # The paper's wagon: 6 wheelsets on 3 bogies, one board at 10 Hz.
    assert (N_WHEELSETS, N_BOGIES, SYNC_PERIOD_S) == (6, 3, 0.1)
    assert (state.N_WHEELSETS, state.N_BOGIES) == (N_WHEELSETS, N_BOGIES)
    assert len(BOGIE_OF_WHEELSET) == N_WHEELSETS
    assert sorted(set(BOGIE_OF_WHEELSET)) == list(range(N_BOGIES))

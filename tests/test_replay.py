"""`wsp replay`: recorded HIL traces replay bit-exactly; edits, losses and bad files
are caught and named.

The reference traces in tests/data/ were recorded from real HIL runs (firmware and
plant as processes over SocketCAN) by tools/make_reference_traces.py.
"""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import pytest

from can_dbc import Codec
from hil.cli import main as wsp
from hil.replay import replay_file
from hil.trace import FLAG_EXTENDED, RawFrame, TraceError, read_raw

DATA = Path(__file__).resolve().parent / "data"
NO_PULSES = {"Pulse1": 0, "Pulse2": 0, "Pulse3": 0}
"""ValveCommand's pulses of a board that does not pulse (every command lasts the tick)."""
REGENERATE = (
    "the firmware core no longer reproduces the reference trace {name}. If the "
    "controller was changed on purpose, regenerate the traces with "
    "`.venv/bin/python tools/make_reference_traces.py` (real HIL runs; see its "
    "docstring), check the new behaviour and commit them; otherwise this is a regression"
)
LOCKSTEP = ["paper-dry-loaded_lockstep.log.gz", "paper-degraded-loaded_lockstep.log.gz"]
REALTIME = ["degraded-loaded-40_realtime.log.gz"]
BLF = "paper-degraded-loaded_lockstep.blf"
DEGRADED = DATA / "paper-degraded-loaded_lockstep.log.gz"


def write_candump(path: Path, frames: list[RawFrame], channel: str = "can0") -> Path:
    """Frames as can-utils' candump -L lines (no rx/tx mark)."""
    with open(path, "w") as f:
        for ts, aid, data, flags, _ch, _w in frames:
            ident = f"{aid:08X}" if flags & FLAG_EXTENDED else f"{aid:03X}"
            f.write(f"({ts:.6f}) {channel} {ident}#{data.hex().upper()}\n")
    return path


def _edit_valve(frames: list[RawFrame], tick: int, bogie: int, fix_crc: bool) -> int:
    """Toggle NO of `bogie` (1-based) in the ValveCommand of `tick`; returns its index."""
    codec = Codec()
    for i, (ts, aid, data, flags, ch, w) in enumerate(frames):
        if aid != 0x020:
            continue
        name, sig = codec.decode(aid, data, scaling=False)
        if sig["Tick"] != tick:
            continue
        sig[f"NO{bogie}"] ^= 1
        counter = sig.pop("AliveCounter")
        del sig["Crc"]
        new = codec.encode(name, sig, counter, scaling=False)
        if not fix_crc:
            new = data[:1] + new[1:]
        frames[i] = (ts, aid, new, flags, ch, w)
        return i
    raise AssertionError(f"no ValveCommand with Tick {tick}")


# --------------------------------------------------------------------------- references


@pytest.mark.parametrize("name", LOCKSTEP + REALTIME + [BLF])
def test_reference_traces_replay_bit_exactly(name: str) -> None:
    res = replay_file(DATA / name)
    assert res.identical, (
        REGENERATE.format(name=name) + f"\nfirst divergence: {res.first_divergence}"
    )
    assert res.divergences == 0 and res.compared == res.valve_commands > 100
    assert res.safe_state is not None and res.safe_state["all_zero"]
    assert res.status_mismatches == 0 and res.creep_mismatches == 0, (
        REGENERATE.format(name=name) + f"\n{res.first_status_mismatch}"
    )


def test_modes_are_detected() -> None:
    assert replay_file(DATA / LOCKSTEP[0]).mode == "lockstep"
    assert replay_file(DATA / REALTIME[0]).mode == "realtime"


def test_reference_traces_exercise_the_valves() -> None:
    """The degraded reference releases (otherwise bit-exact would prove little)."""
    frames = read_raw(DEGRADED)
    released = {f[2][1] >> 4 | f[2][2] << 4 for f in frames if f[1] == 0x020}
    assert len(released) > 3  # fill, hold and release on several bogies


def test_cli_identical_exits_0_and_writes_json(tmp_path: Path, capsys) -> None:
    out = tmp_path / "summary.json"
    assert wsp(["replay", str(DATA / LOCKSTEP[1]), "--json", str(out)]) == 0
    assert "IDENTICAL" in capsys.readouterr().out
    summary = json.loads(out.read_text())
    assert summary["identical"] is True and summary["divergences"] == 0
    assert summary["mode"] == "lockstep" and summary["frames_per_s"] > 0


def test_cli_replays_a_run_folder(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    shutil.copyfile(DATA / BLF, run / "trace.blf")
    assert wsp(["replay", str(run)]) == 0


# --------------------------------------------------------------------------- divergences


@pytest.mark.parametrize("fix_crc", [True, False])
def test_one_edited_valve_frame_is_caught_at_its_tick(
    tmp_path: Path, capsys, fix_crc: bool
) -> None:
    frames = read_raw(DEGRADED)
    i = _edit_valve(frames, tick=150, bogie=2, fix_crc=fix_crc)
    path = write_candump(tmp_path / "edited.log", frames)
    res = replay_file(path)
    assert not res.identical
    d = res.first_divergence
    assert d is not None and d.kind == "valves" and d.tick == 150 and d.bogies == [2]
    assert d.where == i + 1  # the line of the edited frame
    assert d.inputs is not None and len(d.inputs["pulse_count"]) == 6
    assert res.divergent_ticks == [150]
    kinds = {x.kind for x in res.all_divergences}
    assert kinds == ({"valves"} if fix_crc else {"valves", "crc"})
    assert wsp(["replay", str(path)]) == 1
    out = capsys.readouterr().out
    assert "tick 150" in out and "bogie 2" in out and "DIVERGES" in out


def test_a_lost_valve_frame_is_reported_missing(tmp_path: Path) -> None:
    frames = read_raw(DEGRADED)
    lost = next(i for i, f in enumerate(frames) if f[1] == 0x020 and f[2][3] == 77)
    del frames[lost]
    res = replay_file(write_candump(tmp_path / "lost.log", frames))
    assert res.first_divergence is not None
    assert res.first_divergence.kind == "missing" and res.first_divergence.tick == 77
    assert {d.kind for d in res.all_divergences} == {"missing", "alive_counter"}


def test_controller_off_trace_diverges_from_paper() -> None:
    """Replaying a paper run as if the firmware ran with --controller off."""
    res = replay_file(DEGRADED, controller="off")
    assert not res.identical and res.first_divergence is not None


# --------------------------------------------------------------------------- by hand


def _hand_trace(
    codec: Codec, ticks: int, valves: dict[int, int] | None = None, probe: bool = False
) -> list[str]:
    """A wagon at standstill, lockstep, written line by line as can-utils' candump -L
    writes it: six encoder readings, Sync k, then the firmware's three frames. The
    controller has no speed at standstill: FILL (all valves 0) on every tick; with
    ``probe`` (the adaptive logic) bogie 1 releases (NO1 = NC1 = 1) from tick 1 on, its
    power-up probe (firmware/adaptive.py: every encoder without a pulse bounds its
    speed below the cut-off from the first reading after the seed, and the probe's
    release outlasts these traces)."""
    lines: list[str] = []
    t = 1700000000.0
    counters = [0] * 6
    for k in range(ticks):
        for j in range(6):
            data = codec.encode(
                f"EncoderReading{j + 1}",
                {"PulseCount": 100 * j, "EdgeTime": 1000 + j, "SampleTime": 1000 + 100000 * k},
                counters[j],
                scaling=False,
            )
            counters[j] = (counters[j] + 1) % 16
            lines.append(f"({t:.6f}) can0 {0x101 + j:03X}#{data.hex().upper()}")
            t += 0.0001
        lines.append(f"({t:.6f}) can0 010#{k:02X}00{(100 * k) & 0xFF:02X}000000")
        no1 = (valves or {}).get(k, 0)
        nc1 = 0
        if probe and k >= 1:
            no1 = nc1 = 1
        vc = codec.encode(
            "ValveCommand",
            {"NO1": no1, "NC1": nc1, "NO2": 0, "NC2": 0, "NO3": 0, "NC3": 0, "Tick": k} | NO_PULSES,
            k % 16,
            scaling=False,
        )
        lines.append(f"({t + 0.001:.6f}) can0 020#{vc.hex().upper()}")
        t += 0.1
    vc = codec.encode(
        "ValveCommand",
        {"NO1": 0, "NC1": 0, "NO2": 0, "NC2": 0, "NO3": 0, "NC3": 0, "Tick": ticks} | NO_PULSES,
        ticks % 16,
        scaling=False,
    )
    lines.append(f"({t:.6f}) can0 020#{vc.hex().upper()}")  # safe state at SIGTERM
    return lines


def test_a_hand_written_candump_log_replays(tmp_path: Path) -> None:
    codec = Codec()
    path = tmp_path / "hand.log"
    lines = _hand_trace(codec, 5)
    lines.insert(3, "(1700000000.000300) can0 7FF#DEADBEEF")  # unknown to the DBC
    lines.insert(9, "(1700000000.000600) can0 12345678#00")  # extended, unknown
    path.write_text("\n".join(lines) + "\n")
    res = replay_file(path)
    assert res.identical, res.first_divergence
    assert res.ticks == 5 and res.compared == 6 and res.safe_state is not None
    assert res.unknown_frames == 2 and res.unknown_ids == {"0x7FF": 1, "0x12345678": 1}


def test_a_hand_written_hold_the_core_would_not_give_is_caught(tmp_path: Path) -> None:
    path = tmp_path / "hand.log"
    path.write_text("\n".join(_hand_trace(Codec(), 5, valves={3: 1})) + "\n")
    res = replay_file(path)
    d = res.first_divergence
    assert d is not None and d.tick == 3 and d.bogies == [1]
    assert d.expected is not None and d.expected["mode"][0] == "hold"
    assert d.got is not None and d.got["mode"][0] == "fill"


def test_a_gzipped_hand_written_log_replays(tmp_path: Path) -> None:
    path = tmp_path / "hand.log.gz"
    with gzip.open(path, "wt") as f:
        f.write("\n".join(_hand_trace(Codec(), 3)) + "\n")
    assert replay_file(path).identical


def _diag_lines(
    codec: Codec,
    t: float,
    raw_factors: list[int],
    *,
    startup: int,
    nvm: int,
    logic: int,
    learned: int,
) -> list[str]:
    """The board's two diagnostic frames (WspDiag1 0x202, WspDiag2 0x203), raw values."""
    d1 = {"Startup": startup, "NvmLoad": nvm, "Logic": logic}
    d1.update({f"Learned{n}": learned for n in range(1, 7)})
    d1.update({f"WheelFactor{n}": raw_factors[n - 1] for n in (1, 2, 3)})
    d2 = {f"WheelFactor{n}": raw_factors[n - 1] for n in (4, 5, 6)}
    a = codec.encode("WspDiag1", d1, scaling=False).hex().upper()
    b = codec.encode("WspDiag2", d2, scaling=False).hex().upper()
    return [f"({t:.6f}) can0 202#{a}", f"({t + 0.0001:.6f}) can0 203#{b}"]


def _hand_trace_with_diagnostics(
    codec: Codec, raw_factors: list[int], logic: int, *, periodic: list[int] | None = None
) -> list[str]:
    """The standstill hand trace of 10 ticks, by a board that powered up with
    ``raw_factors`` loaded from its NVM (NvmLoad 0 LOADED, learned) and sends its
    diagnostics after its 10th tick (``periodic``: the factors it then reports)."""
    lines = _hand_trace(codec, 10, probe=logic == 1)
    power_up = _diag_lines(codec, 1699999999.9, raw_factors, startup=1, nvm=0, logic=logic,
                           learned=1)  # fmt: skip
    # after the ValveCommand answering Sync 9 (the 10th tick): 6 encoders, Sync, command
    at = 8 * 10
    assert "#" in lines[at - 1] and lines[at - 1].split()[2].startswith("020#")
    after = _diag_lines(codec, float(lines[at - 1][1:18]) + 0.001, periodic or raw_factors,
                        startup=0, nvm=0, logic=logic, learned=1)  # fmt: skip
    return power_up + lines[:at] + after + lines[at:]


# 0.99, 1.0125, 1.0, 0.975, 1.005, 1.02 as WheelFactor raw: (x - 0.5) * 65536
HAND_FACTORS = [32113, 33587, 32768, 31949, 33096, 34079]


def test_a_board_that_loaded_factors_replays_from_its_power_up(tmp_path: Path) -> None:
    codec = Codec()
    path = tmp_path / "diag.log"
    path.write_text("\n".join(_hand_trace_with_diagnostics(codec, HAND_FACTORS, 1)) + "\n")
    res = replay_file(path, strict=True)
    assert res.identical, res.first_status_mismatch
    assert res.logic == "adaptive" and res.diag_compared == 4 and res.diag_mismatches == 0
    assert res.power_up is not None and res.power_up["nvm_load"] == "LOADED"
    assert res.power_up["factors_raw"] == HAND_FACTORS


def test_diagnostics_that_differ_or_are_missing_are_counted(tmp_path: Path) -> None:
    codec = Codec()
    other = HAND_FACTORS[:5] + [HAND_FACTORS[5] + 1]  # one LSB off on wheelset 6
    path = tmp_path / "off.log"
    path.write_text(
        "\n".join(_hand_trace_with_diagnostics(codec, HAND_FACTORS, 1, periodic=other)) + "\n"
    )
    res = replay_file(path, strict=True)
    assert res.diag_mismatches == 1 and not res.identical
    assert res.first_status_mismatch is not None
    assert res.first_status_mismatch["frame"] == "WspDiag2"
    assert replay_file(path).identical  # without --strict only the valves decide
    lines = _hand_trace_with_diagnostics(codec, HAND_FACTORS, 1)
    dropped = [ln for ln in lines if " 203#" not in ln or ln.startswith("(1699")]
    path.write_text("\n".join(dropped) + "\n")
    res = replay_file(path, strict=True)  # the periodic WspDiag2 is due and missing
    assert res.diag_mismatches == 1 and res.first_status_mismatch is not None
    assert res.first_status_mismatch["recorded_raw"] is None


def test_the_logic_comes_from_the_diagnostics(tmp_path: Path) -> None:
    codec = Codec()
    path = tmp_path / "paper.log"
    path.write_text("\n".join(_hand_trace_with_diagnostics(codec, [32768] * 6, 0)) + "\n")
    res = replay_file(path, strict=True)
    assert res.logic == "paper" and res.identical, res.first_status_mismatch
    res = replay_file(path, strict=True, controller="adaptive")  # told otherwise
    assert res.logic == "adaptive" and res.diag_mismatches >= 1  # Logic differs
    assert replay_file(DEGRADED).logic == "paper"  # no diagnostics: the paper's board


# --------------------------------------------------------------------------- bad files


def _cli_error(capsys, *argv: str) -> str:
    assert wsp(["replay", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
    return err


def test_truncated_blf_is_an_error(tmp_path: Path, capsys) -> None:
    data = (DATA / BLF).read_bytes()
    path = tmp_path / "cut.blf"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(TraceError, match="truncated BLF"):
        read_raw(path)
    assert "cut.blf" in _cli_error(capsys, str(path))


def test_garbage_lines_name_the_line(tmp_path: Path, capsys) -> None:
    path = tmp_path / "garbage.log"
    lines = _hand_trace(Codec(), 3)
    lines.insert(4, "this is not a frame")
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(TraceError, match=r"garbage\.log:5: not a candump"):
        read_raw(path)
    err = _cli_error(capsys, str(path))
    assert "garbage.log:5" in err
    for bad in ("(1.0) can0 101#XYZ", "(1.0) can0 1#00", "1.0 can0 101#00", "(x) can0 101#00"):
        path.write_text(bad + "\n")
        with pytest.raises(TraceError, match=r":1: not a candump"):
            read_raw(path)


def test_wrong_extension_and_empty_and_missing(tmp_path: Path, capsys) -> None:
    wrong = tmp_path / "trace.txt"
    wrong.write_text("(1.0) can0 101#00\n")
    assert "not a trace format" in _cli_error(capsys, str(wrong))
    empty = tmp_path / "empty.log"
    empty.write_text("")
    assert "empty" in _cli_error(capsys, str(empty))
    blank = tmp_path / "blank.log"
    blank.write_text("\n\n")
    assert "no CAN frames" in _cli_error(capsys, str(blank))
    assert "no such file" in _cli_error(capsys, str(tmp_path / "nope.blf"))
    not_blf = tmp_path / "fake.blf"
    not_blf.write_bytes(b"hello world, this is not a BLF file at all" * 10)
    assert "not a BLF" in _cli_error(capsys, str(not_blf))
    binary = tmp_path / "binary.log"
    binary.write_bytes(bytes(range(256)) * 4)
    assert "binary.log" in _cli_error(capsys, str(binary))


def test_a_trace_without_valve_commands_is_an_error(tmp_path: Path, capsys) -> None:
    frames = [f for f in read_raw(DEGRADED) if f[1] != 0x020]
    path = write_candump(tmp_path / "plant_only.log", frames)
    assert "no ValveCommand" in _cli_error(capsys, str(path))


def test_bad_frames_are_counted_not_fed(tmp_path: Path) -> None:
    """A bad CRC on an encoder frame: rejected as the firmware rejects it; the next
    frame of that encoder then jumps its alive counter by 2, which the firmware's
    checker (max_delta 1) rejects as well."""
    frames = read_raw(DEGRADED)
    i = next(i for i, f in enumerate(frames) if f[1] == 0x103 and i > 3000)
    ts, aid, data, flags, ch, w = frames[i]
    frames[i] = (ts, aid, bytes([data[0] ^ 0xFF]) + data[1:], flags, ch, w)
    res = replay_file(write_candump(tmp_path / "crc.log", frames))
    assert res.rejected == {"CrcError": 1, "counter_wrong_sequence": 1}


def _late_read(frames: list[RawFrame], n_moved: int) -> tuple[list[RawFrame], int]:
    """The realtime reference as a board short of CPU would have left it: at a tick in
    mid-run, the first `n_moved` encoder frames after its ValveCommand were already in
    the recorder (so recorded before the command) but not yet read by the board. Returns
    the reordered frames and the index of that tick's ValveCommand."""
    vcs = [i for i, f in enumerate(frames) if f[1] == 0x020]
    i_vc = vcs[len(vcs) // 2]
    after = [i for i in range(i_vc + 1, vcs[len(vcs) // 2 + 1]) if 0x101 <= frames[i][1] <= 0x106]
    moved = after[:n_moved]
    rest = [f for i, f in enumerate(frames) if i not in moved]
    at = rest.index(frames[i_vc])
    return rest[:at] + [frames[i] for i in moved] + rest[at:], i_vc


def test_frames_the_board_read_late_are_realigned_to_the_next_tick() -> None:
    from hil import replay as replay_mod

    frames = read_raw(DATA / REALTIME[0])
    base = replay_mod.Replayer(strict=True).replay(frames, mode="realtime")
    assert base.identical and base.realigned_ticks == 0
    late, _ = _late_read(frames, 3)
    res = replay_mod.Replayer(strict=True).replay(late, mode="realtime")
    assert res.identical, res.first_divergence or res.first_status_mismatch
    assert res.realigned_ticks == 1 and res.ticks == base.ticks
    # without realignment the same trace does not reproduce that tick's outputs
    plain = replay_mod.Replayer(strict=True, realign_max_frames=0).replay(late, mode="realtime")
    assert not plain.identical and plain.realigned_ticks == 0

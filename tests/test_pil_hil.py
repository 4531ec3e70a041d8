"""HIL with the M4 board image (``wsp hil --firmware m4``) over a real SocketCAN vcan0.

One run of this file as a script (``python tests/test_pil_hil.py OUT``) makes every
case on vcan0: lockstep runs of the paper scenario and of the dry one with the board,
with the paper controller and with the adaptive one (each run's image is built for
its controller), and the reduced fault campaign with ``--firmware m4`` (the default
controller, adaptive). On the host's vcan0 each run's ``python -m hil.pil`` starts
its own QEMU; otherwise the cases run in one UML guest boot, and the board's QEMU
runs on the host for that session (hil.pil.uml), started afresh with the run's image
for every firmware start.
The tests then judge the outputs here, against the in-process simulation computed
now (``wsp sim``: the controllers as they are, no stored numbers). When no vcan0 can
be had they FAIL: a HIL check that did not run is not a pass.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import pytest

ROOT = Path(__file__).resolve().parent.parent
LEAN = ["--tick-latches-only", "--truth-period", "0.1"]


class Case(NamedTuple):
    scenario: str
    controller: str


CASES = {
    "m4_paper": Case("paper-degraded-loaded", "paper"),
    "m4_dry": Case("dry-loaded-30", "paper"),
    "m4_adaptive": Case("paper-degraded-loaded", "adaptive"),
    "m4_adaptive_dry": Case("dry-loaded-30", "adaptive"),
}


def _drive(out: Path) -> int:
    """The driver: every case, then the campaign; status.json holds their statuses."""
    from hil.campaign import REDUCED_FAULTS, REDUCED_SCENARIOS, run_campaign

    status: dict[str, int] = {}
    for name, case in CASES.items():
        argv = [sys.executable, "-m", "hil.cli", "hil", "--firmware", "m4", "--mode",
                "lockstep", "--no-plots", "--out", str(out / name), "--scenario",
                case.scenario, "--controller", case.controller, *LEAN]  # fmt: skip
        with open(out / f"{name}.log", "w") as log:
            status[name] = subprocess.run(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                          check=False, timeout=900).returncode  # fmt: skip
    # The reduced campaign as `wsp faults --reduced --firmware m4` runs it: the default
    # controller's image (the guest session starts each run's own).
    rows = run_campaign(out / "campaign", REDUCED_SCENARIOS, REDUCED_FAULTS, firmware="m4")
    status["campaign"] = 0 if all(r["passed"] for r in rows) else 1
    (out / "status.json").write_text(json.dumps(status))
    return 0


def _qemu_processes(image_dir: Path) -> list[int]:
    """PIDs of QEMU processes running an image of `image_dir`."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if (
            cmd
            and cmd[0].endswith(b"qemu-system-arm")
            and str(image_dir).encode() in b" ".join(cmd)
        ):
            pids.append(int(entry.name))
    return pids


@pytest.fixture(scope="module")
def pil_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from hil.campaign import CONTROLLER, REDUCED_SCENARIOS
    from hil.hil_run import HilSettings, prepare_firmware, uml_firmware_session
    from hil.pil.image import BOARD_BUILD_DIR
    from hil.vcan import host_has_vcan

    out = tmp_path_factory.mktemp("pil")
    runs = [*CASES.values(), *(Case(s, CONTROLLER) for s in REDUCED_SCENARIOS)]
    for case in runs:  # builds the images (and the toolchain if missing)
        prepare_firmware(HilSettings(case.scenario, controller=case.controller, firmware="m4"))
    st = HilSettings("paper-degraded-loaded", firmware="m4")
    argv = [sys.executable, str(Path(__file__).resolve()), str(out)]
    if host_has_vcan("vcan0") and host_has_vcan("vcan1"):
        rc = subprocess.run(argv, cwd=ROOT, check=False, timeout=3000).returncode
    else:
        from hil.uml import run_in_guest

        with uml_firmware_session(st, out) as guest_env:
            rc = run_in_guest(argv, cwd=str(ROOT), env=guest_env, timeout_s=3000,
                              log_path=str(out / "guest.log"))  # fmt: skip
    assert _qemu_processes(BOARD_BUILD_DIR) == [], "a QEMU board outlived the HIL runs"
    guest_log = out / "guest.log"
    tail = guest_log.read_text()[-3000:] if guest_log.exists() else ""
    assert rc == 0, f"no vcan0 could be had, or the PIL driver failed (status {rc}):\n{tail}"
    return out


def _status(out: Path) -> dict[str, int]:
    return json.loads((out / "status.json").read_text())


@pytest.mark.parametrize("name", list(CASES))
def test_m4_lockstep_equals_in_process_sim(pil_out: Path, name: str) -> None:
    from test_hil import _offline_ticks

    from hil.trace import read_trace

    assert _status(pil_out)[name] == 0, (pil_out / f"{name}.log").read_text()[-2000:]
    trace = read_trace(pil_out / name / "trace.log")
    scenario, controller = CASES[name]
    expected, distance = _offline_ticks(scenario, controller)
    answered = trace.valve_commands[: len(expected)]
    got = [(vc.no, vc.nc) for vc in answered]
    assert [vc.tick for vc in answered] == list(range(len(expected)))
    first_diff = next((k for k, (a, b) in enumerate(zip(got, expected, strict=False)) if a != b),
                      None)  # fmt: skip
    assert first_diff is None, (
        f"tick {first_diff}: m4 {got[first_diff]} != sim {expected[first_diff]}"
    )
    assert len(got) == len(expected)
    m = json.loads((pil_out / name / "metrics.json").read_text())
    assert m["stopped"] is True and m["firmware"] == "m4" and m["controller"] == controller
    assert abs(m["stopping_distance_m"] - distance) <= 0.0015  # the Stop frame's 1 mm LSB
    assert m["firmware_exit"] == 0 and m["plant_exit"] == 0
    last = trace.valve_commands[-1]  # the board's answer to slcan C: valves de-energised
    assert last.no == (0, 0, 0) and last.nc == (0, 0, 0)
    assert len(trace.valve_commands) == len(expected) + 1


@pytest.mark.parametrize("name", list(CASES))
def test_replay_of_the_m4_trace_is_identical(pil_out: Path, name: str) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "hil.cli", "replay", str(pil_out / name)],
        cwd=ROOT, capture_output=True, text=True, check=False, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "IDENTICAL" in done.stdout


@pytest.mark.parametrize("name", list(CASES))
def test_board_statistics_come_over_its_service_channel(pil_out: Path, name: str) -> None:
    fw = json.loads((pil_out / name / "firmware_stats.json").read_text())
    m = json.loads((pil_out / name / "metrics.json").read_text())
    assert fw["counters_complete"] is True and fw["board_close"] == [], fw["last_error"]
    ticks = m["valve_command_frames"] - 1  # one per Sync, plus the safe-state command
    assert fw["ticks"] == ticks and fw["ticks_profiled"] == ticks
    assert fw["frames_in"] == 7 * ticks  # lean: six latches and the Sync per tick
    assert fw["link"]["malformed_lines"] == 0 and fw["link"]["rx_overruns"] == 0
    assert fw["link"]["tx_dropped"] == 0 and fw["send_errors"] == 0
    # -icount: SysTick's 25 MHz over QEMU's 2^7 ns per instruction = 3.2 counts each
    assert fw["clock_calibration"]["counts_per_instruction"] == pytest.approx(3.2, abs=0.01)
    ipt = fw["instructions_per_tick"]
    assert 0 < ipt["median"] <= ipt["worst"] <= 20_000  # issue 13's budget per step


def test_reduced_fault_campaign_passes_with_m4(pil_out: Path) -> None:
    from hil import campaign

    summary = json.loads((pil_out / "campaign" / "faults.json").read_text())
    assert summary["controller"] == campaign.CONTROLLER  # what `wsp faults` runs by default
    assert [r["fault"] for r in summary["rows"]] == list(campaign.REDUCED_FAULTS)
    assert summary["runs"] > 0 and summary["passed"] == summary["runs"], summary
    assert _status(pil_out)["campaign"] == 0


def test_no_board_answer_is_taken_for_a_lost_one(pil_out: Path) -> None:
    """In the campaign's runs whose fault loses, alters or adds no frame and leaves the
    board running, the plant misses no ValveCommand: each answer, however late the
    emulated board sends it, is waited for (hil.firmwares, ``fault_wait_s``)."""
    summary = json.loads((pil_out / "campaign" / "faults.json").read_text())
    judged = 0
    for row in summary["rows"]:
        run = Path(row["run_dir"])
        gw = json.loads((run / "gateway_stats.json").read_text())
        touched = sum(gw[k] for k in ("dropped", "duplicated", "corrupted", "delayed", "flooded"))
        if touched or row["fault"].startswith("kill"):
            continue
        judged += 1
        plant = json.loads((run / "plant_stats.json").read_text())
        assert plant["missed_commands"] == 0, (row["fault"], plant)
    assert judged >= 3  # stuck, dead and the two radius faults of REDUCED_FAULTS


if __name__ == "__main__":
    raise SystemExit(_drive(Path(sys.argv[1])))

"""The UML guest: a real SocketCAN vcan0 where the host kernel has no CAN.

These tests boot the guest (about 1-2 s each) and must fail, not skip, when no
vcan0 can be had: the hardware-in-the-loop suite depends on it.  The first run
fetches the kernel into the cache (see ``hil.uml.cache.cache_dir``).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest

from hil import uml

ROOT = Path(__file__).resolve().parents[1]

# Frames exchanged over vcan0 between two processes in the guest.
FRAMES = [
    {"id": 0x000, "ext": False, "rtr": False, "fd": False, "data": ""},
    {"id": 0x123, "ext": False, "rtr": False, "fd": False, "data": "00010203040506ff"},
    {"id": 0x7FF, "ext": False, "rtr": False, "fd": False, "data": "a5"},
    {"id": 0x1FFFFFFF, "ext": True, "rtr": False, "fd": False, "data": "deadbeef"},
    {"id": 0x18FEF100, "ext": True, "rtr": False, "fd": False, "data": "0102030405060708"},
    {"id": 0x321, "ext": False, "rtr": True, "fd": False, "data": ""},
    {"id": 0x456, "ext": False, "rtr": False, "fd": True, "data": "11" * 12},
    {"id": 0x1ABCDE, "ext": True, "rtr": False, "fd": True, "data": bytes(range(64)).hex()},
]

RECEIVER = r"""
import json, sys
import can

out_path, n = sys.argv[1], int(sys.argv[2])
bus = can.Bus(interface="socketcan", channel="vcan0", fd=True)
bus.send(can.Message(arbitration_id=0x7E1, data=b"ready", is_extended_id=False))
got = []
while len(got) < n:
    m = bus.recv(timeout=20.0)
    if m is None:
        break
    if m.arbitration_id in (0x7E1, 0x7E2) and not m.is_extended_id:
        continue
    got.append({"id": m.arbitration_id, "ext": m.is_extended_id,
                "rtr": m.is_remote_frame, "fd": m.is_fd, "data": bytes(m.data).hex()})
    # Echo it back on 0x7E2 so the sender sees a second process answering.
    bus.send(can.Message(arbitration_id=0x7E2, data=m.data[:8], is_extended_id=False))
with open(out_path, "w") as fh:
    json.dump(got, fh)
bus.shutdown()
sys.exit(0 if len(got) == n else 3)
"""

SENDER = r"""
import json, subprocess, sys
import can

frames = json.loads(sys.argv[1])
out_path, receiver = sys.argv[2], sys.argv[3]
bus = can.Bus(interface="socketcan", channel="vcan0", fd=True,
              can_filters=[{"can_id": 0x7E1, "can_mask": 0x7FF, "extended": False},
                           {"can_id": 0x7E2, "can_mask": 0x7FF, "extended": False}])
child = subprocess.Popen([sys.executable, "-c", receiver, out_path, str(len(frames))])
ready = bus.recv(timeout=30.0)
assert ready is not None and bytes(ready.data) == b"ready", ready
for f in frames:
    data = bytes.fromhex(f["data"])
    msg = can.Message(arbitration_id=f["id"], is_extended_id=f["ext"],
                      is_remote_frame=f["rtr"], is_fd=f["fd"], data=data)
    bus.send(msg)
    echo = bus.recv(timeout=5.0)
    assert echo is not None and echo.arbitration_id == 0x7E2, echo
    assert bytes(echo.data) == data[:8], (echo, f)
rc = child.wait(timeout=30)
bus.shutdown()
print(f"sent {len(frames)} frames over vcan0, receiver exited {rc}")
sys.exit(rc)
"""


def _leftovers(res: uml.GuestResult) -> list[str]:
    """Live host processes that belong to that guest: its kernel (umid on the command
    line) and every process in the kernel's session (UML's helpers). Another guest
    running on the machine at the same time (a soak, a second test run) is not one."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2 :].split()  # state, ppid, pgrp, session, ...
        comm = stat[stat.find("(") + 1 : stat.rfind(")")]
        if fields[0] == "Z":
            continue
        sid = int(fields[3])
        if res.umid in cmdline or (res.pid and sid == res.pid):
            found.append(f"{entry} {comm} {cmdline[:120]}")
    return found


def _assert_clean(res: uml.GuestResult) -> None:
    assert _leftovers(res) == []
    assert not list(Path(tempfile.gettempdir()).glob(f"{res.umid}-*"))


def test_frames_cross_vcan0_between_two_processes(tmp_path: Path) -> None:
    out = tmp_path / "received.json"
    res = uml.run_guest(
        [sys.executable, "-c", SENDER, json.dumps(FRAMES), str(out), RECEIVER],
        cwd=str(ROOT),
        timeout_s=120,
    )
    assert res.returncode == 0, "\n".join(res.console_tail)
    assert json.loads(out.read_text()) == FRAMES
    _assert_clean(res)


def test_nonzero_exit_code_env_and_log_path(tmp_path: Path) -> None:
    log = tmp_path / "guest.log"
    script = textwrap.dedent(
        """
        echo "cwd=$PWD wsp=$WSP_TEST_VALUE unbuffered=$PYTHONUNBUFFERED"
        read line && echo "stdin not empty: $line"
        ip -o link show vcan0 | grep -q 'UP' && echo vcan0-up
        echo oops >&2
        exit 42
        """
    )
    rc = uml.run_in_guest(
        ["sh", "-c", script],
        cwd=str(tmp_path),
        env={"WSP_TEST_VALUE": "a b'c"},
        timeout_s=60,
        log_path=str(log),
    )
    assert rc == 42
    text = log.read_text()
    assert f"cwd={tmp_path} wsp=a b'c unbuffered=1" in text
    assert "stdin not empty" not in text
    assert "vcan0-up" in text
    assert "oops" in text


def test_timeout_kills_guest_and_leaves_nothing(tmp_path: Path) -> None:
    res = uml.run_guest(["sleep", "60"], cwd=str(tmp_path), timeout_s=3)
    assert res.returncode == uml.RC_TIMEOUT
    assert res.timed_out
    _assert_clean(res)


def test_guest_dying_early_is_reported_and_cleaned(tmp_path: Path, capsys) -> None:
    # The command powers the guest off before init can write the exit code.
    res = uml.run_guest(
        ["sh", "-c", "echo o > /proc/sysrq-trigger; sleep 30"], cwd=str(tmp_path), timeout_s=60
    )
    assert res.returncode == uml.RC_GUEST_FAILED
    assert "failed before reporting an exit code" in capsys.readouterr().err
    _assert_clean(res)


_OWNER = """
import sys, uuid
uuid.uuid4 = lambda: uuid.UUID(sys.argv[1])  # a umid the test knows beforehand
from hil import uml
uml.run_guest(["sleep", "60"], cwd=sys.argv[2], timeout_s=120)
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_guest_dies_with_the_process_that_booted_it(tmp_path: Path, sig: int) -> None:
    """SIGTERM unwinds run_guest's clean-up; even SIGKILL of the owner takes the guest
    down (PR_SET_PDEATHSIG), so no guest outlives a killed test run."""
    import uuid

    u = uuid.uuid4()
    owner = subprocess.Popen(
        [sys.executable, "-c", _OWNER, str(u), str(tmp_path)], cwd=Path(__file__).parent.parent
    )
    umid_prefix = f"wsp-{owner.pid}-{u.hex[:10]}"
    res = uml.GuestResult(0, umid_prefix, None, 0.0, [])
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not _leftovers(res):
        time.sleep(0.2)
    assert _leftovers(res), "the guest did not start"
    kernel_pid = int(_leftovers(res)[0].split()[0])  # found by umid: the UML kernel
    res = uml.GuestResult(0, umid_prefix, None, 0.0, [], pid=kernel_pid)
    while time.monotonic() < deadline and len(_leftovers(res)) < 2:
        time.sleep(0.2)
    assert len(_leftovers(res)) > 1  # the kernel and its helpers, by session
    time.sleep(1.0)
    owner.send_signal(sig)
    owner.wait(30)
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and _leftovers(res):
        time.sleep(0.2)
    left = _leftovers(res)
    for d in Path(tempfile.gettempdir()).glob(f"{umid_prefix}-*"):
        if sig == signal.SIGTERM:
            left.append(f"work directory {d} left behind")
        shutil.rmtree(d, ignore_errors=True)  # after SIGKILL nobody could remove it
    assert left == []

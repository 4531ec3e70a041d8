"""The host processes of one guest: stopping all of them, and tying them to their owner.

UML runs as a kernel process that forks helper processes; the guest is started in a
session of its own (``start_new_session``), so the session id, which is the kernel's
PID, finds every one of them in ``/proc``.  No guest outlives the process that booted
it: the kernel gets SIGKILL when its parent dies (PR_SET_PDEATHSIG; its helpers die with
it), and SIGTERM to the owner unwinds its clean-up like Ctrl-C.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

__all__ = ["die_with_parent", "kill_session", "session_members", "sigterm_unwinds", "stop"]


def session_members(sid: int) -> list[int]:
    """Host PIDs whose session id is ``sid`` (UML and all its helper processes)."""
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2 :].split()
        # fields[0] is the state, [1] ppid, [2] pgrp, [3] session.
        if len(fields) > 3 and int(fields[3]) == sid and fields[0] != "Z":
            pids.append(int(entry))
    return pids


def die_with_parent() -> None:  # runs in the child between fork and exec
    """The child (a UML kernel, a QEMU) gets SIGKILL when the process that booted it
    dies, even by SIGKILL: nothing it starts outlives its owner.

    SIGKILL, not SIGTERM: UML's SIGTERM handler can spin instead of exiting (a UML
    kernel was seen at 99 % CPU minutes after its owner was killed, on a loaded
    machine), and nobody is left to follow it with SIGKILL.  UML's helper processes
    die with their kernel (within 0.25 s of a SIGKILL to it, measured); the owner's work
    directory, where UML keeps its umid files, is left as any SIGKILL leaves it.  A
    live owner still stops its guest with SIGTERM first (``stop``)."""
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG


@contextlib.contextmanager
def sigterm_unwinds() -> Iterator[None]:
    """In the main thread, SIGTERM raises SystemExit while the guest runs, so the
    clean-up below (stop the guest, remove its files) runs as for Ctrl-C."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def stop(proc: subprocess.Popen[bytes]) -> None:
    """Stop UML and every helper process it forked (they share its session)."""
    if proc.poll() is None:
        # SIGTERM makes UML kill and reap its helpers and exit at once.
        with contextlib.suppress(ProcessLookupError):
            proc.terminate()
        try:
            proc.wait(timeout=2)
        except subprocess.TimeoutExpired:
            pass
    kill_session(proc.pid)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=5)


def kill_session(sid: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(sid, signal.SIGKILL)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        left = session_members(sid)
        if not left:
            return
        for pid in left:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        time.sleep(0.02)

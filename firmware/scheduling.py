"""Real-time scheduling for the processes that keep time (the board's tick, the player).

A Linux process under the normal policy waits behind any other runnable process
when its deadline comes (the plant and the recorder on one bench machine, other jobs
on a shared one); under SCHED_FIFO it preempts them at once. What it cannot help
against: the host descheduling a whole virtual machine (UML guest, CI runner), and
a CPU that is busy with other SCHED_FIFO work.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator


def set_realtime_priority(priority: int, who: str) -> str:
    """SCHED_FIFO at `priority` (1-99) for this process; returns the policy now in
    force ("fifo:N", or "other" after a one-line warning on stderr naming `who`)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        print(
            f"{who}: warning: cannot run as SCHED_FIFO {priority} ({exc}); give the "
            "process CAP_SYS_NICE or an rtprio limit (ulimit -r) for steady timing",
            file=sys.stderr,
        )
        return "other"
    return f"fifo:{priority}"


@contextlib.contextmanager
def realtime_priority(priority: int, who: str) -> Iterator[str]:
    """`set_realtime_priority` for the duration of a `with` block, then the policy and
    priority from before (for commands that may run inside a longer-lived process)."""
    try:
        old = (os.sched_getscheduler(0), os.sched_getparam(0))
    except (OSError, AttributeError):
        old = None
    policy = set_realtime_priority(priority, who)
    try:
        yield policy
    finally:
        if old is not None and policy != "other":
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, old[0], old[1])

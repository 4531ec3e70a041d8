"""A User-Mode Linux (UML) guest that has a real SocketCAN ``vcan0``.

Many kernels the project runs on (containers, WSL2, some CI runners) have no CAN
support at all.  This package fetches Debian's ``user-mode-linux`` kernel into a
private cache and boots it as an ordinary process with the host's root file system
shared read-write through hostfs, so the project, its venv and the temporary
folders are at the same paths inside the guest.  The guest loads the CAN modules,
brings up ``vcan0``, runs one command and powers off; the command's exit code comes
back through a file.

Nothing is installed system-wide and the host's apt configuration is not changed:
packages are fetched with a private apt state in a temporary directory.

- ``hil.uml.debian``: finding a Debian mirror, apt-get with a private state, dpkg -x;
- ``hil.uml.cache``: the cached kernel, libc and CAN modules (``ensure_uml``);
- ``hil.uml.guest``: one boot: init script, console, exit code (``run_guest``);
- ``hil.uml.session``: the guest's host processes, stopped together, tied to their owner;
- ``hil.uml.cli``: ``python -m hil.uml fetch | check | run``;
- ``hil.uml.check_vcan``: the program ``check`` runs inside the guest.
"""

from __future__ import annotations

from hil.uml.cache import UmlInstall, cache_dir, ensure_uml
from hil.uml.cli import main
from hil.uml.errors import UmlError
from hil.uml.guest import (
    RC_GUEST_FAILED,
    RC_TIMEOUT,
    GuestResult,
    run_guest,
    run_in_guest,
    run_on_vcan0,
)

__all__ = [
    "RC_GUEST_FAILED",
    "RC_TIMEOUT",
    "GuestResult",
    "UmlError",
    "UmlInstall",
    "cache_dir",
    "ensure_uml",
    "main",
    "run_guest",
    "run_in_guest",
    "run_on_vcan0",
]

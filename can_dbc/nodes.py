"""Which node sends and which receives each message, as the DBC's nodes say.

``BU_: PLANT WSP_BOARD RECORDER`` names the nodes; a message's sender is on its
``BO_`` line and its receivers on its signals. Every list of message names a process
needs (the board's acceptance filters, the gateway's routing, the player's frames)
is one of these groups, so that a new message needs no edit outside the DBC and the
node that sends it.
"""

from __future__ import annotations

from can_dbc._db import shared_database

PLANT = "PLANT"
"""The plant simulator node."""
WSP_BOARD = "WSP_BOARD"
"""The controller board node (the firmware under test)."""
RECORDER = "RECORDER"
"""The passive recorder node."""


def nodes() -> tuple[str, ...]:
    """The nodes of the DBC, in ``BU_`` order."""
    return tuple(n.name for n in shared_database().nodes)


def _check(node: str) -> None:
    if node not in nodes():
        raise ValueError(f"wsp.dbc has no node {node!r}; its nodes are {', '.join(nodes())}")


def sent_by(node: str) -> tuple[str, ...]:
    """Names of the messages ``node`` sends, in DBC order."""
    _check(node)
    return tuple(m.name for m in shared_database().messages if node in m.senders)


def received_by(node: str) -> tuple[str, ...]:
    """Names of the messages with a signal ``node`` receives, in DBC order."""
    _check(node)
    return tuple(
        m.name for m in shared_database().messages if any(node in s.receivers for s in m.signals)
    )


def protected() -> tuple[str, ...]:
    """Names of the E2E-protected messages (``E2EProfile`` = ``Profile2``), in DBC order."""
    from can_dbc.codec import shared_codec

    codec = shared_codec()
    return tuple(n for n in codec.message_names if codec.is_protected(n))

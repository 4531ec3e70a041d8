"""Where the DBC lives and how to load it."""

from __future__ import annotations

import functools
from pathlib import Path

import cantools
from cantools.database.can import Database

DBC_PATH: Path = Path(__file__).resolve().with_name("wsp.dbc")
"""Absolute path of the one CAN contract, ``can_dbc/wsp.dbc``."""


def load_database(path: str | Path | None = None, *, strict: bool = True) -> Database:
    """Load the WSP DBC (or another DBC at ``path``) as a cantools CAN database.

    ``strict=True`` makes cantools reject overlapping signals and signals that do not
    fit their message. A fresh database object is returned on every call.
    """
    db = cantools.database.load_file(str(path or DBC_PATH), database_format="dbc", strict=strict)
    if not isinstance(db, Database):  # pragma: no cover - a .dbc always loads as CAN
        raise TypeError(f"{path or DBC_PATH} is not a CAN database")
    return db


@functools.lru_cache(maxsize=1)
def shared_database() -> Database:
    """One parsed ``wsp.dbc`` per process, for the layouts compiled from it.

    Parsing costs about 20 ms. Treat the result as read-only; ``load_database`` gives a
    private copy to edit.
    """
    return load_database()

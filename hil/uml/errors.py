"""The one exception of the UML guest: a failure a person has to act on."""

from __future__ import annotations


class UmlError(RuntimeError):
    """A failure to fetch, prepare or boot the guest, with a message meant for a person."""

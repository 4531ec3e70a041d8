"""Physical cases: one value per axis, a stable id, expansion of blocks, sampling.

A case's id is a hash of its canonical axis values in the fixed order of
`axes.AXES`, so it does not depend on the order axes or values are written in a
file, on the block a case comes from, on sampling or on the executor.
"""

from __future__ import annotations

import hashlib
import itertools
import random
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from hil.matrix.axes import AXIS_NAMES

CASE_ID_HEX = 12


@dataclass(frozen=True, slots=True)
class Case:
    """One physical case: every axis at one canonical value (see hil.matrix.axes)."""

    speed_kmh: str
    load: str
    adhesion: str
    radius_spread_pct: str
    radius_draw: str
    brake: str
    brake_start_s: str
    valve_latency_s: str

    @property
    def id(self) -> str:
        text = ";".join(f"{name}={getattr(self, name)}" for name in AXIS_NAMES)
        return hashlib.sha256(text.encode()).hexdigest()[:CASE_ID_HEX]

    def values(self) -> dict[str, str]:
        return {name: getattr(self, name) for name in AXIS_NAMES}

    def describe(self) -> str:
        return ", ".join(f"{k} {v}" for k, v in self.values().items())


def expand(blocks: Iterable[Mapping[str, Sequence[str]]]) -> list[Case]:
    """Union of each block's cross product (every axis listed with its values),
    without repeats, sorted by case id."""
    by_id: dict[str, Case] = {}
    for block in blocks:
        for combo in itertools.product(*(block[name] for name in AXIS_NAMES)):
            case = Case(*combo)
            other = by_id.setdefault(case.id, case)
            if other != case:  # pragma: no cover - a 48-bit hash collision
                raise RuntimeError(f"case id {case.id} shared by {other} and {case}")
    return [by_id[k] for k in sorted(by_id)]


def sample(cases: Sequence[Case], n: int, seed: int) -> list[Case]:
    """A seeded random sample of `n` cases (all of them if n >= their number), drawn
    from the cases in id order, so the same matrix, n and seed give the same sample
    whatever the file's order; returned sorted by id."""
    ordered = sorted(cases, key=lambda c: c.id)
    if n >= len(ordered):
        return ordered
    chosen = random.Random(seed).sample(ordered, n)
    return sorted(chosen, key=lambda c: c.id)

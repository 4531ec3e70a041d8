"""The matrix figures (PNG, matplotlib Agg), from the rows of results.csv.

- utilisation_speed_adhesion.png: median adhesion utilisation in each cell of
  initial speed x adhesion, one panel per controller (medians over the other axes).
- distance_ratio_to_off.png: each run's stopping distance over WSP-off's on its case.
- air_vs_utilisation.png: air consumed against adhesion utilisation, every run.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hil.matrix.summary import label_of, with_off_figures
from hil.plots import dress, plt, save_figure


def _groups(rows: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for r in sorted(rows, key=lambda r: (r["controller"], r["calibration"], r["case"])):
        out.setdefault(label_of(r["controller"], r["calibration"]), []).append(r)
    return out


def utilisation_grid(
    rows: Sequence[dict[str, Any]], adhesions: list[str], speeds: list[float]
) -> np.ndarray:
    """The median utilisation per (adhesion, speed), NaN where no run stopped."""
    grid = np.full((len(adhesions), len(speeds)), np.nan)
    for i, a in enumerate(adhesions):
        for j, v in enumerate(speeds):
            u = [
                r["adhesion_utilisation"]
                for r in rows
                if r["adhesion"] == a
                and float(r["speed_kmh"]) == v
                and r["adhesion_utilisation"] is not None
            ]
            if u:
                grid[i, j] = statistics.median(u)
    return grid


def fig_utilisation(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """The ideal reference is 1 everywhere by definition: not drawn."""
    groups = {k: g for k, g in _groups(rows).items() if g[0]["controller"] != "ideal"}
    adhesions = sorted({r["adhesion"] for r in rows})
    speeds = sorted({float(r["speed_kmh"]) for r in rows})
    n = max(1, len(groups))
    height = 0.3 * len(adhesions) + 2.0
    fig, axes = plt.subplots(
        1, n, figsize=(1.0 * len(speeds) * n + 3.5, height), squeeze=False, sharey=True
    )
    image = None
    for ax, (label, g) in zip(axes[0], groups.items(), strict=False):
        grid = utilisation_grid(g, adhesions, speeds)
        image = ax.imshow(grid, vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
        ax.set_xticks(range(len(speeds)), [f"{s:g}" for s in speeds])
        ax.set_yticks(range(len(adhesions)), adhesions, fontsize=7)
        ax.set_xlabel("initial speed [km/h]")
        ax.set_title(label)
        for i in range(grid.shape[0]):
            for j in range(grid.shape[1]):
                if np.isfinite(grid[i, j]):
                    ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=6)
    if image is not None:
        fig.colorbar(image, ax=axes[0].tolist(), label="median adhesion utilisation")
    fig.suptitle("Adhesion utilisation over speed x adhesion")
    return save_figure(fig, path, tight=False)


def fig_distance_ratio(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    rows = with_off_figures(rows)
    cases = sorted({r["case"] for r in rows})
    index = {c: i for i, c in enumerate(cases)}
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for label, g in _groups(rows).items():
        pts = [
            (index[r["case"]], r["distance_ratio_to_off"])
            for r in g
            if r["controller"] != "off" and r["distance_ratio_to_off"] is not None
        ]
        if pts:
            xs, ys = zip(*pts, strict=True)
            ax.scatter(xs, ys, s=10, label=label)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("case (in id order)")
    ax.set_ylabel("stopping distance / WSP-off's [-]")
    ax.set_title("Stopping distance relative to WSP-off, per run")
    dress(ax)
    return save_figure(fig, path)


def fig_air(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 5))
    for label, g in _groups(rows).items():
        pts = [(r["adhesion_utilisation"], r["air_consumed_nl"]) for r in g]
        pts = [(x, y) for x, y in pts if x is not None]
        if pts:
            xs, ys = zip(*pts, strict=True)
            ax.scatter(xs, ys, s=10, label=label)
    ax.set_xlabel("adhesion utilisation [-]")
    ax.set_ylabel("air consumed [NL]")
    ax.set_title("Air against adhesion utilisation, per run")
    dress(ax)
    return save_figure(fig, path)


def write_figures(rows: Sequence[dict[str, Any]], out_dir: Path) -> list[Path]:
    return [
        fig_utilisation(rows, out_dir / "utilisation_speed_adhesion.png"),
        fig_distance_ratio(rows, out_dir / "distance_ratio_to_off.png"),
        fig_air(rows, out_dir / "air_vs_utilisation.png"),
    ]

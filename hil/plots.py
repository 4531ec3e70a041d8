"""The paper's figures as PNG files (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from can_dbc import N_WHEELSETS  # noqa: E402
from hil.series import Series  # noqa: E402
from plant_sim.adhesion import contact_patch, creep_force  # noqa: E402
from plant_sim.params import G_MPS2, WagonParams  # noqa: E402

BOGIE_NAMES = ("bogie 1 (extremity)", "bogie 2 (middle)", "bogie 3 (extremity)")
DPI = 110  # every PNG the project writes: about 1000 px across at the figure sizes here


def dress(ax: Any, fontsize: int = 8, **legend: Any) -> None:
    """The grid and legend every axes of these figures has."""
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=fontsize, **legend)


def save_figure(fig: Any, path: Path, tight: bool = True) -> Path:
    """Lay out (unless ``tight`` is False: a figure with a colour bar lays itself
    out), write the PNG and free the figure; returns ``path``."""
    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def fig8_adhesion(params: WagonParams, path: Path) -> Path:
    """Figure 8: adhesion coefficient F/N against creep at several speeds, both sets."""
    wheel_load = params.wagon.mass_kg * G_MPS2 / (2 * N_WHEELSETS)
    patch = contact_patch(params.contact, wheel_load)
    creep = np.linspace(0.0, 0.3, 601)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, cond in zip(axes, ("dry", "degraded"), strict=True):
        p = params.polach(cond)
        for kmh in (10, 30, 60, 90, 120):
            v = kmh / 3.6
            f = [creep_force(p, patch, float(s), v) / wheel_load for s in creep]
            ax.plot(creep * 100, f, label=f"{kmh} km/h")
        ax.set_title(f"Polach, {cond} (Table 1)")
        ax.set_xlabel("longitudinal creep [%]")
        ax.set_ylabel("adhesion coefficient F/N [-]")
        dress(ax)
    return save_figure(fig, path)


def fig9_speeds(s: Series, path: Path, title: str) -> Path:
    """Figures 9/10: vehicle speed and wheelset peripheral speeds (omega R)."""
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for j in range(s.wheel_speed.shape[1]):
        ax.plot(s.t, s.wheel_speed[:, j] * 3.6, lw=0.9, label=f"wheelset {j + 1}")
    ax.plot(s.t, s.v * 3.6, "k", lw=2.0, label="vehicle")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("speed [km/h]")
    ax.set_title(title)
    dress(ax, ncol=2)
    return save_figure(fig, path)


def fig11_pressures(s: Series, path: Path, title: str, reference: Series | None = None) -> Path:
    """Figure 11: cylinder pressure per bogie (bar gauge) with WSP status on the right."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    mode = s.bogie_mode()
    for b, ax in enumerate(axes):
        ax.plot(s.t, s.p_cyl[:, b], "b", lw=1.2, label=f"P_b{b + 1} cylinder")
        if reference is not None:
            ax.plot(reference.t, reference.p_cyl[:, b], "g--", lw=1.0, label="without WSP")
        ax.set_ylabel("pressure [bar g]")
        ax.set_ylim(-0.1, 4.0)
        ax.grid(True, alpha=0.3)
        ax2 = ax.twinx()
        ax2.step(s.t, mode[:, b], "r", lw=0.8, where="post", label="WSP status")
        ax2.set_yticks([0, 1, 2, 3], ["fill", "hold", "release", "both"])
        ax2.set_ylim(-0.2, 3.5)
        ax.set_title(BOGIE_NAMES[b], fontsize=9)
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title)
    return save_figure(fig, path)


def fig11_air(runs: dict[str, Series], path: Path, title: str) -> Path:
    """Figure 11 beside other logics: each bogie's cylinder pressure (bar gauge) for
    every run, and below them the auxiliary reservoirs (bar gauge), which every
    venting of a cylinder draws down (the brake's air, EN 15595's air consumption)."""
    styles = ["-", "--", ":", "-."]
    fig, axes = plt.subplots(4, 1, figsize=(9, 9.5), sharex=True)
    for i, (label, s) in enumerate(runs.items()):
        st = styles[i % len(styles)]
        for b in range(3):
            axes[b].plot(s.t, s.p_cyl[:, b], st, lw=1.1, label=label)
        axes[3].plot(s.t, s.p_aux.min(axis=1), st, lw=1.3, label=f"{label} (lower of the two)")
    for b in range(3):
        axes[b].set_title(f"{BOGIE_NAMES[b]}: cylinder", fontsize=9)
        axes[b].set_ylabel("pressure [bar g]")
        axes[b].set_ylim(-0.1, 4.0)
    axes[3].set_title("auxiliary reservoirs", fontsize=9)
    axes[3].set_ylabel("pressure [bar g]")
    axes[3].set_xlabel("time [s]")
    for ax in axes:
        dress(ax, 7, loc="upper right")
    fig.suptitle(title)
    return save_figure(fig, path)


def fig12_decel_distance(runs: dict[str, Series], path: Path, title: str) -> Path:
    """Figure 12: vehicle acceleration and distance, one line style per run."""
    styles = ["-", "--", ":", "-."]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for i, (label, s) in enumerate(runs.items()):
        st = styles[i % len(styles)]
        a1.plot(s.t, s.accel, st, lw=1.0, label=label)
        a2.plot(s.t, s.x, st, lw=1.4, label=label)
    a1.set_ylabel("acceleration [m/s^2]")
    a2.set_ylabel("distance since brake command [m]")
    a2.set_xlabel("time [s]")
    for a in (a1, a2):
        dress(a)
    fig.suptitle(title)
    return save_figure(fig, path)


def write_run_plots(
    s: Series, params: WagonParams, out: Path, label: str, reference: Series | None = None
) -> list[Path]:
    """The standard set for one run: Figures 8, 9, 11, 12."""
    out.mkdir(parents=True, exist_ok=True)
    runs = {label: s}
    if reference is not None:
        runs["WSP off"] = reference
    return [
        fig8_adhesion(params, out / "fig08_adhesion.png"),
        fig9_speeds(s, out / "fig09_speeds.png", f"Vehicle and wheelset speeds, {label}"),
        fig11_pressures(s, out / "fig11_pressures.png", f"Brake cylinders, {label}", reference),
        fig12_decel_distance(runs, out / "fig12_decel_distance.png", "Deceleration and distance"),
    ]

"""`make demo`: the paper's case with `off`, `paper`, `adaptive` and `ideal`, compared.

Runs paper-degraded-loaded in-process with the four controllers, prints the
comparison table, and writes the paper's Figures 8-12 to out/demo/: Figure 10 (the
speeds with WSP) and Figure 11 (the cylinder pressures and the WSP status) for both
logics, Figure 11 of the two logics side by side with the auxiliary reservoirs (the
air), and Figure 12 with every run. When a vcan0 can be had (on the host, or in the
User-Mode Linux guest), the same case is then run hardware-in-the-loop with the three
valve controllers and compared too.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from hil.metrics import format_table
from hil.offline import simulate
from hil.plots import (
    fig8_adhesion,
    fig9_speeds,
    fig11_air,
    fig11_pressures,
    fig12_decel_distance,
)
from plant_sim.params import load_params
from plant_sim.scenario import load_scenario

SCENARIO = "paper-degraded-loaded"
CONTROLLERS = ("off", "paper", "adaptive", "ideal")
"""Side by side: no WSP, the paper's logic, the default (adaptive) logic, the limit."""
HIL_CONTROLLERS = ("off", "paper", "adaptive")


def run_offline(out: Path) -> dict[str, dict[str, object]]:
    sc = load_scenario(SCENARIO)
    params = load_params(sc.wagon)
    results = {}
    series = {}
    for name in CONTROLLERS:
        res, metrics = simulate(sc, params, name)
        results[name] = metrics
        series[name] = res.series
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(results, indent=2) + "\n")
    fig8_adhesion(params, out / "fig08_adhesion.png")
    fig9_speeds(series["off"], out / "fig09_speeds_wsp_off.png", "Figure 9: WSP off")
    for logic in ("paper", "adaptive"):
        fig9_speeds(
            series[logic], out / f"fig10_speeds_wsp_{logic}.png", f"Figure 10: WSP on ({logic})"
        )
        fig11_pressures(
            series[logic],
            out / f"fig11_pressures_{logic}.png",
            f"Figure 11: WSP on ({logic})",
            series["off"],
        )
    fig11_air(
        {
            "WSP paper": series["paper"],
            "WSP adaptive": series["adaptive"],
            "WSP off": series["off"],
        },
        out / "fig11_paper_vs_adaptive.png",
        "Figure 11, both logics: cylinder pressures and the air left in the reservoirs",
    )
    fig12_decel_distance(
        {
            "WSP on (adaptive)": series["adaptive"],
            "WSP on (paper)": series["paper"],
            "WSP off": series["off"],
            "ideal": series["ideal"],
        },
        out / "fig12_decel_distance.png",
        "Figure 12: deceleration and distance",
    )
    print(f"scenario {sc.name}: {sc.description}")
    print("in-process simulation (wsp sim):")
    print(format_table(results))
    print(f"figures and metrics in {out}/")
    return results


HIL_OPTIONS = ["--tick-latches-only"]


def run_hil_all(out: Path) -> dict[str, dict[str, object]]:
    """The same case as a lockstep HIL run over vcan0, with every valve controller
    (each run with a fresh NVM: the board starts unlearned, as the in-process run)."""
    from hil.hil_run import NVM_FILE
    from hil.vcan import host_has_vcan

    use_uml = not host_has_vcan("vcan0")
    where = "in the User-Mode Linux guest's vcan0" if use_uml else "on the host's vcan0"
    print(f"\nhardware-in-the-loop, lockstep, {where}:", flush=True)
    results: dict[str, dict[str, object]] = {}
    for controller in HIL_CONTROLLERS:
        run_dir = out / f"hil_{controller}"
        (run_dir / NVM_FILE).unlink(missing_ok=True)
        argv = [sys.executable, "-m", "hil.cli", "hil", "--scenario", SCENARIO,
                "--controller", controller, "--mode", "lockstep", "--out", str(run_dir),
                *HIL_OPTIONS]  # fmt: skip
        if use_uml:
            argv.append("--uml")
        rc = subprocess.run(argv, stdout=subprocess.DEVNULL, check=False).returncode
        metrics_path = run_dir / "metrics.json"
        if rc != 0 or not metrics_path.exists():
            print(f"HIL run with {controller} failed (status {rc}); see {run_dir}/")
            continue
        results[f"hil {controller}"] = json.loads(metrics_path.read_text())
    return results


def main() -> int:
    out = Path("out/demo")
    offline = run_offline(out)
    hil = run_hil_all(out)
    if hil:
        sims = {f"sim {c}": offline[c] for c in ("paper", "adaptive")}
        print(format_table({**sims, **hil}))
        dirs = ", ".join(f"{out}/hil_{c}" for c in HIL_CONTROLLERS)
        print(f"HIL traces (.log, .blf), metrics and figures in {dirs}")
    return 0 if len(hil) == len(HIL_CONTROLLERS) else 1


if __name__ == "__main__":
    sys.exit(main())

"""`make demo`: the paper's case with `off`, `paper` and `ideal`, compared.

Runs paper-degraded-loaded in-process with the three controllers, prints the
comparison table, and writes the paper's Figures 8-12 to out/demo/. When a vcan0
can be had (on the host, or in the User-Mode Linux guest), the same case is then
run hardware-in-the-loop with both valve controllers and compared too.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hil.cli.sim import format_table, simulate
from hil.plots import fig8_adhesion, fig9_speeds, fig11_pressures, fig12_decel_distance
from plant_sim.params import load_params
from plant_sim.scenario import load_scenario

SCENARIO = "paper-degraded-loaded"


def run_offline(out: Path) -> dict[str, dict[str, object]]:
    sc = load_scenario(SCENARIO)
    params = load_params(sc.wagon)
    results = {}
    series = {}
    for name in ("off", "paper", "ideal"):
        res, metrics = simulate(sc, params, name)
        results[name] = metrics
        series[name] = res.series
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(results, indent=2) + "\n")
    fig8_adhesion(params, out / "fig08_adhesion.png")
    fig9_speeds(series["off"], out / "fig09_speeds_wsp_off.png", "Figure 9: WSP off")
    fig9_speeds(series["paper"], out / "fig10_speeds_wsp_paper.png", "Figure 10: WSP on (paper)")
    fig11_pressures(
        series["paper"], out / "fig11_pressures.png", "Figure 11: WSP on (paper)", series["off"]
    )
    fig12_decel_distance(
        {"WSP on (paper)": series["paper"], "WSP off": series["off"], "ideal": series["ideal"]},
        out / "fig12_decel_distance.png",
        "Figure 12: deceleration and distance",
    )
    print(f"scenario {sc.name}: {sc.description}")
    print("in-process simulation (wsp sim):")
    print(format_table(results))
    print(f"figures and metrics in {out}/")
    return results


def main() -> int:
    out = Path("out/demo")
    run_offline(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

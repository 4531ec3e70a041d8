"""`wsp sim`: run a scenario in-process, plant and controller in one loop."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from hil.metrics import compute_metrics
from hil.offline import CONTROLLERS, RunResult, run
from plant_sim.params import WagonParams, load_params
from plant_sim.scenario import Scenario, load_scenario


def add_subparser(sub: Any) -> None:
    p = sub.add_parser("sim", help="run a scenario in-process (plant + controller)")
    p.add_argument("--scenario", required=True, help="scenario name (plant_sim/scenarios) or path")
    p.add_argument("--controller", choices=CONTROLLERS, default="paper")
    p.add_argument("--params", help="wagon parameter file (default: the scenario's wagon)")
    p.add_argument("--json", type=Path, help="write the metrics JSON here")
    p.add_argument("--plots", type=Path, help="write the PNG figures into this folder")
    p.add_argument("--time-step", type=float, help="override run.time_step_s [s]")
    p.add_argument("--latency", type=float, help="override run.valve_latency_s [s]")
    p.add_argument("--flow-model", choices=("iso6358", "orifice"), help="valve flow law")
    p.set_defaults(func=main)


def scenario_from_args(args: argparse.Namespace) -> tuple[Scenario, WagonParams]:
    overrides: dict[str, float | str] = {}
    if getattr(args, "time_step", None) is not None:
        overrides["time_step_s"] = args.time_step
    if getattr(args, "latency", None) is not None:
        overrides["valve_latency_s"] = args.latency
    if getattr(args, "flow_model", None) is not None:
        overrides["flow_model"] = args.flow_model
    sc = load_scenario(args.scenario, **overrides)
    params = load_params(args.params or sc.wagon)
    return sc, params


def make_controller(name: str, sc: Scenario) -> Any:
    if name == "paper":
        from hil.paper_controller import PaperController

        return PaperController.from_scenario(sc)
    return None


def simulate(
    sc: Scenario, params: WagonParams, controller: str
) -> tuple[RunResult, dict[str, Any]]:
    """Run `controller` and the ideal reference; return the run and its metrics."""
    ideal = run(params, sc, None, ideal=True)
    res = ideal if controller == "ideal" else run(params, sc, make_controller(controller, sc))
    metrics = compute_metrics(res.series, ideal.series.stopping_distance_m)
    metrics.update(
        {
            "controller": controller,
            "scenario": sc.name,
            "scenario_file": sc.source_path,
            "parameter_file": params.source_path,
            "time_step_s": sc.run.time_step_s,
            "flow_model": sc.run.flow_model,
            "valve_latency_s": sc.run.valve_latency_s,
        }
    )
    return res, metrics


SUMMARY_KEYS = (
    ("stopping_distance_m", "stopping distance [m]"),
    ("ideal_stopping_distance_m", "ideal stopping distance [m]"),
    ("adhesion_utilisation", "adhesion utilisation [-]"),
    ("stopping_time_s", "stopping time [s]"),
    ("locked_time_s", "locked time [s]"),
    ("first_lock_s", "first lock [s]"),
    ("valve_cycles", "valve cycles per bogie"),
    ("air_consumed_nl", "air consumed [NL]"),
    ("min_aux_reservoir_bar", "min aux reservoir [bar g]"),
)


def format_table(results: dict[str, dict[str, Any]]) -> str:
    names = list(results)
    width = max(len(label) for _, label in SUMMARY_KEYS)
    lines = [" " * width + "".join(f"{n:>18}" for n in names)]
    for key, label in SUMMARY_KEYS:
        cells = []
        for n in names:
            v = results[n].get(key)
            text = (
                "-"
                if v is None
                else (",".join(str(x) for x in v) if isinstance(v, list) else str(v))
            )
            cells.append(f"{text:>18}")
        lines.append(f"{label:<{width}}" + "".join(cells))
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    sc, params = scenario_from_args(args)
    res, metrics = simulate(sc, params, args.controller)
    print(f"scenario {sc.name}: {sc.description}")
    print(format_table({args.controller: metrics}))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(metrics, indent=2) + "\n")
    if args.plots:
        from hil.plots import write_run_plots

        reference = None
        if args.controller == "paper":
            reference = run(params, sc, None).series
        for path in write_run_plots(res.series, params, args.plots, args.controller, reference):
            print(f"wrote {path}")
    return 0 if metrics["stopped"] else 1

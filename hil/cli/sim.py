"""`wsp sim`: run a scenario in-process, plant and controller in one loop."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from hil.metrics import format_table
from hil.offline import CONTROLLERS, CORE_CONTROLLERS, run, simulate
from plant_sim.params import WagonParams, load_params
from plant_sim.scenario import Scenario, load_scenario


def add_subparser(sub: Any) -> None:
    p = sub.add_parser("sim", help="run a scenario in-process (plant + controller)")
    p.add_argument("--scenario", required=True, help="scenario name (plant_sim/scenarios) or path")
    p.add_argument("--controller", choices=CONTROLLERS, default="adaptive")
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
        if args.controller in CORE_CONTROLLERS:
            reference = run(params, sc, None).series
        for path in write_run_plots(res.series, params, args.plots, args.controller, reference):
            print(f"wrote {path}")
    return 0 if metrics["stopped"] else 1

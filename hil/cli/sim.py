"""`wsp sim`: run a scenario in-process, plant and controller in one loop."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

from hil.errors import UserError
from hil.matrix.build import case_scenario, names_a_case
from hil.metrics import format_table
from hil.offline import CONTROLLERS, CORE_CONTROLLERS, make_controller, run, simulate
from hil.paper_controller import PaperController
from hil.tick_log import TickLog
from plant_sim.params import WagonParams, load_params
from plant_sim.scenario import Scenario, load_scenario


def add_subparser(sub: Any) -> None:
    p = sub.add_parser("sim", help="run a scenario in-process (plant + controller)")
    p.add_argument(
        "--scenario",
        required=True,
        help="scenario name (plant_sim/scenarios) or path, or a matrix case MATRIX:CASE "
        "(results.csv's scenario column, e.g. en15595-like:fc076fc33221)",
    )
    p.add_argument("--controller", choices=CONTROLLERS, default="adaptive")
    p.add_argument("--params", help="wagon parameter file (default: the scenario's wagon)")
    p.add_argument(
        "--calibration",
        help="the core's calibration TOML for paper or adaptive (default: the controller's, "
        "firmware/calibration/paper.toml or default.toml); its [logic] mode picks the logic",
    )
    p.add_argument("--json", type=Path, help="write the metrics JSON here")
    p.add_argument("--plots", type=Path, help="write the PNG figures into this folder")
    p.add_argument("--time-step", type=float, help="override run.time_step_s [s]")
    p.add_argument("--latency", type=float, help="override run.valve_latency_s [s]")
    p.add_argument("--flow-model", choices=("iso6358", "orifice"), help="valve flow law")
    p.add_argument(
        "--ticks",
        type=Path,
        help="write a CSV of every controller tick here: the core's readings, states and "
        "(adaptive) pressure estimate beside the plant's truth (paper, adaptive only)",
    )
    p.set_defaults(func=main)


def scenario_from_args(args: argparse.Namespace) -> tuple[Scenario, WagonParams]:
    overrides: dict[str, float | str] = {}
    if getattr(args, "time_step", None) is not None:
        overrides["time_step_s"] = args.time_step
    if getattr(args, "latency", None) is not None:
        overrides["valve_latency_s"] = args.latency
    if getattr(args, "flow_model", None) is not None:
        overrides["flow_model"] = args.flow_model
    if names_a_case(args.scenario):
        sc, params = case_scenario(args.scenario)
        if overrides:
            settings: dict[str, Any] = dict(overrides)
            sc = dataclasses.replace(sc, run=dataclasses.replace(sc.run, **settings))
        if args.params:
            params = load_params(args.params)
        return sc, params
    sc = load_scenario(args.scenario, **overrides)
    params = load_params(args.params or sc.wagon)
    return sc, params


def main(args: argparse.Namespace) -> int:
    sc, params = scenario_from_args(args)
    for option, given in (("--calibration", args.calibration), ("--ticks", args.ticks)):
        if given and args.controller not in CORE_CONTROLLERS:
            raise UserError(
                f"{option} is the firmware core's; controller {args.controller!r} has none: "
                f"use --controller {' or '.join(CORE_CONTROLLERS)}"
            )
    log = None
    if args.ticks:
        core = make_controller(args.controller, sc, args.calibration)
        assert isinstance(core, PaperController)
        log = TickLog(core)
        res, metrics = simulate(sc, params, args.controller, instance=log)
    else:
        res, metrics = simulate(sc, params, args.controller, args.calibration)
    print(f"scenario {sc.name}: {sc.description}")
    print(format_table({args.controller: metrics}))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(metrics, indent=2) + "\n")
    if log is not None:
        log.write_csv(args.ticks)
        print(f"wrote {args.ticks} ({len(log.rows)} ticks)")
    if args.plots:
        from hil.plots import write_run_plots

        reference = None
        if args.controller in CORE_CONTROLLERS:
            reference = run(params, sc, None).series
        for path in write_run_plots(res.series, params, args.plots, args.controller, reference):
            print(f"wrote {path}")
    return 0 if metrics["stopped"] else 1

"""A case's Scenario and WagonParams, built in memory from its axis values.

The run settings, encoders' pulse wheels and clocks are the scenario defaults
(plant_sim.scenario); only what an axis names differs. The wheel radii are drawn
from a generator seeded by the case id, so a case has the same wheels on every
machine and in every process.
"""

from __future__ import annotations

import dataclasses
import random
from functools import lru_cache
from pathlib import Path

from hil.matrix.axes import (
    ALTERNATING_DECEL_MPS2,
    AdhesionPattern,
    fmt_number,
    parse_adhesion,
    parse_brake,
    payload_fraction,
)
from hil.matrix.cases import Case
from hil.matrix.errors import MatrixError
from hil.matrix.spec import load_matrix
from plant_sim.params import N_WHEELSETS, WagonParams, load_params, params_at_payload
from plant_sim.scenario import (
    Adhesion,
    AdhesionStretch,
    BrakeCommand,
    Encoders,
    RunSettings,
    Scenario,
    load_scenario,
    resolve_scenario_path,
)
from plant_sim.tomlfields import to_toml


@lru_cache(maxsize=64)
def wagon_params(load: str) -> WagonParams:
    """The shipped sets for 'empty' and 'loaded'; in between, their interpolation."""
    if load in ("empty", "loaded"):
        return load_params(load)
    return params_at_payload(load_params("empty"), load_params("loaded"), payload_fraction(load))


def adhesion_of(pattern: AdhesionPattern, span_m: float) -> Adhesion:
    """The scenario's adhesion; an alternating pattern is laid over `span_m`."""
    k, x, length = pattern.kind, pattern.at_m, pattern.length_m
    if k in ("dry", "degraded"):
        return Adhesion(condition=k, mu0_scale=pattern.mu0_scale)
    if k in ("drop", "recovery"):
        first, then = ("dry", "degraded") if k == "drop" else ("degraded", "dry")
        stretches = [AdhesionStretch(0.0, first)]
        if x > 0.0:
            stretches.append(AdhesionStretch(x, then))
        else:
            stretches = [AdhesionStretch(0.0, then)]
    elif k == "patch":
        stretches = [AdhesionStretch(0.0, "dry")] if x > 0.0 else []
        stretches += [AdhesionStretch(x, "degraded"), AdhesionStretch(x + length, "dry")]
    else:  # alternating: x m dry, length m degraded, repeated
        stretches = []
        at = 0.0
        while at < span_m:
            stretches += [AdhesionStretch(at, "dry"), AdhesionStretch(at + x, "degraded")]
            at += x + length
        stretches.append(AdhesionStretch(at, "dry"))
    return Adhesion(profile=tuple(stretches), mu0_scale=pattern.mu0_scale)


def wheel_radii_m(case: Case, nominal_m: float) -> tuple[float, ...]:
    """Each wheelset's true radius: nominal x (1 + u), u uniform in +-spread %, drawn
    from a generator seeded by the case id (str seeds hash with SHA-512: the same in
    every process, whatever PYTHONHASHSEED)."""
    spread = float(case.radius_spread_pct) / 100.0
    if spread == 0.0:
        return (nominal_m,) * N_WHEELSETS
    rng = random.Random(f"wheel-radii:{case.id}")
    return tuple(nominal_m * (1.0 + spread * rng.uniform(-1.0, 1.0)) for _ in range(N_WHEELSETS))


def build_case(case: Case, matrix_name: str) -> tuple[Scenario, WagonParams]:
    params = wagon_params(case.load)
    brake = parse_brake(case.brake)
    radii = wheel_radii_m(case, params.wagon.wheel_radius_m)
    v0 = float(case.speed_kmh) / 3.6
    span_m = v0 * float(case.brake_start_s) + v0 * v0 / (2.0 * ALTERNATING_DECEL_MPS2)
    scenario = Scenario(
        name=f"{matrix_name}:{case.id}",
        description=case.describe(),
        wagon=case.load,
        initial_speed_kmh=float(case.speed_kmh),
        adhesion=adhesion_of(parse_adhesion(case.adhesion), span_m),
        brake=BrakeCommand(
            command=brake.command, start_s=float(case.brake_start_s), regime=brake.regime
        ),
        encoders=dataclasses.replace(Encoders(), wheel_radius_m=radii),  # type: ignore[arg-type]
        run=dataclasses.replace(RunSettings(), valve_latency_s=float(case.valve_latency_s)),
    )
    return scenario, params


def names_a_case(scenario: str) -> bool:
    """True if a --scenario argument names a matrix case (MATRIX:CASE) rather than a
    scenario: it has a colon and no scenario file of that name or path exists."""
    return ":" in scenario and not resolve_scenario_path(scenario).exists()


def scenario_and_wagon(ref: str) -> tuple[Scenario, WagonParams]:
    """What a --scenario argument names: a matrix case (MATRIX:CASE, ``case_scenario``)
    or a scenario name or file with the wagon it names."""
    if names_a_case(ref):
        return case_scenario(ref)
    sc = load_scenario(ref)
    return sc, load_params(sc.wagon)


def case_scenario(ref: str) -> tuple[Scenario, WagonParams]:
    """The scenario and wagon of one matrix case, named as results.csv's scenario
    column names it: MATRIX:CASE, MATRIX a shipped matrix or a matrix file, CASE the
    case id. Raises MatrixError naming what is wrong (for a --scenario argument that
    names no scenario file either)."""
    matrix, sep, case_id = ref.rpartition(":")
    if not sep or not matrix or not case_id:
        raise MatrixError(
            f"{ref!r}: no scenario of that name or path, nor a matrix case MATRIX:CASE "
            "(e.g. en15595-like:fc076fc33221, as results.csv's scenario column names a run)"
        )
    try:
        spec = load_matrix(matrix)
    except MatrixError as exc:
        raise MatrixError(
            f"{ref}: no scenario of that name or path; as a matrix case: {exc}"
        ) from None
    for case in spec.all_cases():
        if case.id == case_id:
            return build_case(case, spec.name)
    raise MatrixError(
        f"{ref}: no scenario of that name or path, and {case_id!r} is not a case of matrix "
        f"{spec.source}; the ids are results.csv's case column, or: "
        f"wsp matrix --matrix {matrix} --list-cases"
    )


def write_case_files(ref: str, folder: Path) -> Path:
    """Write matrix case `ref` (MATRIX:CASE, as case_scenario) as a scenario file and
    the wagon parameter file it names into `folder` (created); return the scenario
    file's path. Where a scenario name is taken, this path is: `wsp hil` runs a case
    with it, the plant process and the guest read the same files."""
    sc, params = case_scenario(ref)
    stem = ref.rpartition(":")[2]
    folder.mkdir(parents=True, exist_ok=True)
    params_path = (folder / f"case-{stem}-wagon.toml").resolve()
    params_path.write_text(to_toml(params, header=f"Wagon of matrix case {ref} ({sc.wagon})."))
    scenario_path = (folder / f"case-{stem}.toml").resolve()
    sc = dataclasses.replace(sc, wagon=str(params_path))
    scenario_path.write_text(to_toml(sc, header=f"Matrix case {ref}: {sc.description}"))
    return scenario_path


def radii_text(radii: tuple[float, ...]) -> str:
    """The drawn radii as results.csv shows them (mm, 4 decimals: 0.1 um)."""
    return " ".join(fmt_number(round(r * 1e3, 4)) for r in radii)

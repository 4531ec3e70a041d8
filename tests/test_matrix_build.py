"""A case's Scenario and WagonParams: payload interpolation (weighing valve
included), the mu0 scale the plant honours, adhesion patterns along the track, and
wheel radii drawn per case."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest

from hil.matrix.axes import parse_adhesion
from hil.matrix.build import adhesion_of, build_case, wheel_radii_m
from hil.matrix.cases import Case
from hil.offline import run
from hil.paper_controller import calibration_for
from plant_sim import pneumatics as pn
from plant_sim.errors import ParameterError
from plant_sim.params import PARAMS_DIR, load_params, params_at_payload
from plant_sim.plant import BAR, Plant
from plant_sim.scenario import Adhesion, load_scenario

BASE = dict(
    speed_kmh="100",
    load="loaded",
    adhesion="degraded",
    radius_spread_pct="0",
    radius_draw="0",
    brake="emergency:P",
    brake_start_s="1",
    valve_latency_s="0.01",
)


def _case(**kw: str) -> Case:
    return Case(**{**BASE, **kw})


def _masses(name: str) -> tuple[float, list[float]]:
    with open(PARAMS_DIR / f"{name}.toml", "rb") as fh:
        w = tomllib.load(fh)["wagon"]
    return w["mass_kg"], w["bogie_mass_kg"]


@pytest.mark.parametrize("f", [0.25, 0.5, 0.8])
def test_payload_fraction_interpolates_masses_and_weighing_valve(f: float) -> None:
    empty, loaded = load_params("empty"), load_params("loaded")
    p = params_at_payload(empty, loaded, f)
    (m_e, b_e), (m_l, b_l) = _masses("empty"), _masses("loaded")
    assert p.wagon.mass_kg == pytest.approx(m_e + f * (m_l - m_e), rel=1e-12)
    for got, e, full in zip(p.wagon.bogie_mass_kg, b_e, b_l, strict=True):
        assert got == pytest.approx(e + f * (full - e), rel=1e-12)
    assert p.contact == loaded.contact and p.rigging == loaded.rigging  # shared numbers
    # The weighing valve's limit follows the bogie mass (Figure 3: 3.6 bar at 36 t).
    sc = dataclasses.replace(load_scenario("paper-degraded-loaded"))
    plant = Plant(p, sc)
    for b, bogie_kg in enumerate(plant.params.wagon.bogie_mass_kg):
        want = 3.6 * min(1.0, (b_e[b] + f * (b_l[b] - b_e[b])) / 36000.0)
        assert plant.wv_limit_g[b] / BAR == pytest.approx(want, rel=1e-9)
        assert pn.weighing_valve_limit_bar_g(bogie_kg, 36000.0, 3.6) == pytest.approx(want)


def test_payload_ends_are_the_files_and_out_of_range_is_refused() -> None:
    empty, loaded = load_params("empty"), load_params("loaded")
    assert params_at_payload(empty, loaded, 0.0) is empty
    assert params_at_payload(empty, loaded, 1.0) is loaded
    with pytest.raises(ParameterError, match="payload fraction"):
        params_at_payload(empty, loaded, 1.2)
    odd = dataclasses.replace(
        loaded, air=dataclasses.replace(loaded.air, distributor_of_bogie=(0, 0, 1))
    )
    with pytest.raises(ParameterError, match="air.distributor_of_bogie"):
        params_at_payload(empty, odd, 0.5)


def test_mu0_scale_reaches_the_plant_and_lengthens_the_ideal_stop() -> None:
    params = load_params("loaded")
    sc = load_scenario("paper-degraded-loaded")
    half = dataclasses.replace(sc, adhesion=Adhesion(condition="degraded", mu0_scale=0.5))
    plant = Plant(params, half)
    assert plant.polach["degraded"].mu0 == pytest.approx(0.5 * params.contact.degraded.mu0)
    assert plant.polach["dry"].mu0 == pytest.approx(0.5 * params.contact.dry.mu0)
    assert plant.polach["degraded"].k_a == params.contact.degraded.k_a
    with pytest.raises(ValueError, match="mu0_scale"):
        Adhesion(condition="dry", mu0_scale=0.0)
    full = run(params, sc, None, ideal=True).series.stopping_distance_m
    reduced = run(params, half, None, ideal=True).series.stopping_distance_m
    # Half the adhesion limit: the adhesion-limited part of the stop about doubles.
    assert reduced > 1.5 * full


@pytest.mark.parametrize(
    ("text", "want"),
    [
        ("drop@200", [(0.0, "dry"), (200.0, "degraded")]),
        ("recovery@150", [(0.0, "degraded"), (150.0, "dry")]),
        ("patch@100+50", [(0.0, "dry"), (100.0, "degraded"), (150.0, "dry")]),
        ("patch@0+50", [(0.0, "degraded"), (50.0, "dry")]),
    ],
)
def test_adhesion_patterns_along_the_track(text: str, want: list[tuple[float, str]]) -> None:
    adh = adhesion_of(parse_adhesion(text), span_m=1000.0)
    assert [(s.from_m, s.condition) for s in adh.stretches()] == want
    assert adh.mu0_scale == 1.0


def test_alternating_covers_the_span_then_dry() -> None:
    adh = adhesion_of(parse_adhesion("alternating@30+20*0.7"), span_m=400.0)
    st = adh.stretches()
    assert adh.mu0_scale == 0.7
    assert [s.condition for s in st[:4]] == ["dry", "degraded", "dry", "degraded"]
    assert [s.from_m for s in st[:4]] == [0.0, 30.0, 50.0, 80.0]
    assert st[-1].condition == "dry" and st[-1].from_m >= 400.0
    assert st[-2].from_m < 400.0


def test_wheel_radii_drawn_per_case_within_the_spread() -> None:
    nominal = 0.46
    c1 = _case(radius_spread_pct="2")
    r1 = wheel_radii_m(c1, nominal)
    assert r1 == wheel_radii_m(_case(radius_spread_pct="2"), nominal)  # reproducible
    assert len(set(r1)) == 6
    assert all(abs(r / nominal - 1.0) <= 0.02 for r in r1)
    assert wheel_radii_m(_case(radius_spread_pct="2", radius_draw="1"), nominal) != r1
    assert wheel_radii_m(_case(), nominal) == (nominal,) * 6
    # the scenario carries the drawn radii, the controller's calibration the nominal
    sc, params = build_case(c1, "m")
    assert sc.encoders.wheel_radius_m == r1
    assert calibration_for(sc).wheel_radius_m == (params.wagon.wheel_radius_m,) * 6


def test_build_case_sets_every_axis() -> None:
    c = _case(
        speed_kmh="60",
        load="0.5",
        adhesion="drop@300*0.8",
        brake="full_service:G",
        brake_start_s="10",
        valve_latency_s="0.05",
    )
    sc, params = build_case(c, "m")
    assert sc.initial_speed_kmh == 60.0
    assert params.wagon.mass_kg == pytest.approx((34300.0 + 120000.0) / 2)
    assert sc.adhesion.mu0_scale == 0.8
    assert [s.from_m for s in sc.adhesion.stretches()] == [0.0, 300.0]
    assert (sc.brake.command, sc.brake.regime, sc.brake.start_s) == ("full_service", "G", 10.0)
    assert sc.run.valve_latency_s == 0.05
    assert sc.name == f"m:{c.id}"


@pytest.mark.parametrize(
    "load,adhesion", [("empty", "alternating@"), ("loaded", "patch@"), ("0.5", "degraded*")]
)
def test_a_case_written_to_files_reads_back_the_same(tmp_path, load, adhesion) -> None:
    """write_case_files: the scenario and wagon files it writes load (load_scenario,
    load_params, as `wsp hil` and the plant process read them) to what build_case gave."""
    from hil.matrix.build import case_scenario, write_case_files
    from hil.matrix.spec import load_matrix

    spec = load_matrix("en15595-like")
    case = next(
        c for c in spec.all_cases() if str(c.load) == load and c.adhesion.startswith(adhesion)
    )
    ref = f"{spec.name}:{case.id}"
    path = write_case_files(ref, tmp_path / "out")
    assert path == (tmp_path / "out" / f"case-{case.id}.toml").resolve()
    sc = load_scenario(str(path))
    params = load_params(sc.wagon)
    want_sc, want_params = case_scenario(ref)
    assert dataclasses.replace(sc, wagon=want_sc.wagon, source_path="") == want_sc
    assert dataclasses.replace(params, source_path="") == dataclasses.replace(
        want_params, source_path=""
    )
    if adhesion.endswith("@"):  # the stretches along the track survived the trip
        assert len(sc.adhesion.profile) >= 2

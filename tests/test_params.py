"""Wagon parameter files: the shipped variants load; bad files name the file and field."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from plant_sim.errors import ParameterError, PlantInputError
from plant_sim.params import PARAMS_DIR, load_params

LOADED = PARAMS_DIR / "loaded.toml"


def test_shipped_variants_load() -> None:
    loaded = load_params("loaded")
    empty = load_params("empty")
    assert loaded.source_path == str(LOADED)
    assert loaded.wagon.mass_kg == 120000.0  # 20 t per axle, 6 axles (paper)
    assert loaded.wagon.bogie_mass_kg == (40000.0,) * 3
    assert empty.wagon.mass_kg == pytest.approx(34300.0)  # T3000e tare
    assert sum(empty.wagon.bogie_mass_kg) == pytest.approx(34300.0)
    assert loaded.air.distributor_of_bogie == (0, 1, 1)  # paper Figure 2
    assert loaded.distributor.cylinder_max_bar_g == 3.6
    assert loaded.distributor.weighing_full_mass_kg == 36000.0  # Figure 3
    assert loaded.brake_pipe.running_bar_g == 5.0
    assert loaded.brake_pipe.full_service_bar_g == 3.5
    # Loading by path gives the same thing.
    assert load_params(str(LOADED)).wagon == loaded.wagon
    # Middle bogie: one cylinder for two wheelsets; extremity: one per wheelset.
    assert loaded.bogie_cylinder_volume_m3(1) == pytest.approx(0.013)
    assert loaded.bogie_cylinder_volume_m3(0) == pytest.approx(0.016)
    assert [loaded.i_tot_m3(j) for j in range(6)].count(loaded.rigging.i_tot_middle_m3) == 2


def _write(tmp_path: Path, text: str, name: str = "bad.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _edit(pattern: str, repl: str) -> str:
    src = LOADED.read_text()
    out, n = re.subn(pattern, repl, src, count=1, flags=re.M)
    assert n == 1, pattern
    return out


@pytest.mark.parametrize(
    ("pattern", "repl", "must_contain"),
    [
        (r"^mass_kg = .*$", "", ["wagon.mass_kg", "missing"]),
        (r"^mass_kg = .*$", 'mass_kg = "heavy"', ["wagon.mass_kg", "number", "heavy"]),
        (r"^mass_kg = .*$", "mass_kg = true", ["wagon.mass_kg", "number"]),
        (
            r"^bogie_mass_kg = .*$",
            "bogie_mass_kg = [40000.0, 80000.0]",
            ["wagon.bogie_mass_kg", "3"],
        ),
        (
            r"^bogie_mass_kg = .*$",
            'bogie_mass_kg = [40000.0, "x", 40000.0]',
            ["wagon.bogie_mass_kg[1]"],
        ),
        (r"^\[wagon\]$", "[wagon]\ncolour = 1", ["wagon", "unknown", "colour"]),
        (r"^\[air\]$", "[air]\ncompressor = true", ["air", "unknown", "compressor"]),
        (r"^\[contact\.dry\]$", "[contact.wet]\nmu0 = 0.1\n[contact.dry]", ["contact", "wet"]),
        (r"^\[rigging\]$", "[rigging]\n[rigging.extra]", ["rigging", "extra"]),
        (r"^fill_time_s = .*$", "fill_time_s = 0.0", ["distributor.regime_p", "fill_time_s"]),
    ],
)
def test_bad_field_names_file_and_field(tmp_path, pattern, repl, must_contain) -> None:
    path = _write(tmp_path, _edit(pattern, repl))
    with pytest.raises(ParameterError) as info:
        load_params(str(path))
    msg = str(info.value)
    assert str(path) in msg
    for word in must_contain:
        assert word in msg, (word, msg)
    assert "\n" not in msg


@pytest.mark.parametrize(
    ("pattern", "repl", "section", "field"),
    [
        (r"^mass_kg = .*$", "mass_kg = -1.0", "wagon", "mass_kg"),
        (
            r"^bogie_mass_kg = .*$",
            "bogie_mass_kg = [-40000.0, 80000.0, 40000.0]",
            "wagon",
            "bogie_mass_kg[0]",
        ),
        (r"^wheel_radius_m = .*$", "wheel_radius_m = 0.0", "wagon", "wheel_radius_m"),
        (
            r"^critical_pressure_ratio = .*$",
            "critical_pressure_ratio = 1.3",
            "wsp_valve.no",
            "critical_pressure_ratio",
        ),
        (r"^mu0 = .*$", "mu0 = -0.42", "contact.dry", "mu0"),
        (
            r"^distributor_of_bogie = .*$",
            "distributor_of_bogie = [0, 1, 2]",
            "air",
            "distributor_of_bogie[2]",
        ),
        (r"^emergency_bar_g = .*$", "emergency_bar_g = 4.0", "brake_pipe", "emergency_bar_g"),
    ],
)
def test_bad_value_names_file_and_field(tmp_path, pattern, repl, section, field) -> None:
    path = _write(tmp_path, _edit(pattern, repl))
    with pytest.raises(ParameterError) as info:
        load_params(str(path))
    msg = str(info.value)
    assert str(path) in msg
    # The range checks report "section: field must be ..." (not the dotted key).
    assert section in msg and field in msg, msg


def test_bogie_masses_must_add_up(tmp_path) -> None:
    path = _write(tmp_path, _edit(r"^mass_kg = .*$", "mass_kg = 100000.0"))
    with pytest.raises(ParameterError, match="bogie_mass_kg sums to 120000"):
        load_params(str(path))


def test_invalid_toml(tmp_path) -> None:
    path = _write(tmp_path, LOADED.read_text() + "\nthis is = = not toml\n")
    with pytest.raises(ParameterError) as info:
        load_params(str(path))
    assert str(path) in str(info.value)
    assert "not valid TOML" in str(info.value)


def test_missing_table(tmp_path) -> None:
    src = LOADED.read_text()
    start = src.index("[resistance]")
    end = src.index("[rigging]")
    path = _write(tmp_path, src[:start] + src[end:])
    with pytest.raises(ParameterError, match=r"resistance: missing"):
        load_params(str(path))


def test_table_where_a_value_is_expected(tmp_path) -> None:
    path = _write(tmp_path, _edit(r"^\[resistance\]$", "resistance = 3\n[x]"))
    with pytest.raises(ParameterError) as info:
        load_params(str(path))
    assert "resistance" in str(info.value)


def test_unknown_variant_and_missing_file(tmp_path) -> None:
    with pytest.raises(ParameterError, match="no such parameter file.*empty, loaded"):
        load_params("half-loaded")
    with pytest.raises(ParameterError, match="no such parameter file"):
        load_params(str(tmp_path / "absent.toml"))


def test_errors_are_plant_input_errors() -> None:
    assert issubclass(ParameterError, PlantInputError)
    assert issubclass(PlantInputError, ValueError)


def test_polach_condition_lookup() -> None:
    p = load_params("loaded")
    assert p.polach("dry").mu0 == 0.42
    assert p.polach("degraded").mu0 == 0.08
    with pytest.raises(ParameterError, match="icy"):
        p.polach("icy")

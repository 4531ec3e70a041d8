"""Wagon parameter files: the shipped variants load; a variant is its base plus what
differs; bad files name the file and field."""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path

import pytest

from plant_sim.errors import ParameterError, PlantInputError
from plant_sim.params import PARAMS_DIR, load_params

LOADED = PARAMS_DIR / "loaded.toml"
BASE_REF = tomllib.loads(LOADED.read_text())["base"]  # relative to the variant's folder
BASE = PARAMS_DIR / BASE_REF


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


def _copy(tmp_path: Path) -> tuple[Path, Path]:
    """The loaded variant and its base, copied into tmp_path in the same layout."""
    variant, base = tmp_path / "loaded.toml", tmp_path / BASE_REF
    base.parent.mkdir(parents=True, exist_ok=True)
    variant.write_text(LOADED.read_text())
    base.write_text(BASE.read_text())
    return variant, base


def _edit(tmp_path: Path, pattern: str, repl: str) -> tuple[Path, Path]:
    """Copy the loaded variant and its base, edit the first that holds `pattern`
    (the variant first). Returns (the variant to load, the file edited)."""
    variant, base = _copy(tmp_path)
    edited = [f for f in (variant, base) if re.search(pattern, f.read_text(), flags=re.M)]
    assert edited, pattern
    out, n = re.subn(pattern, repl, edited[0].read_text(), count=1, flags=re.M)
    assert n == 1, pattern
    edited[0].write_text(out)
    return variant, edited[0]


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
    variant, path = _edit(tmp_path, pattern, repl)
    with pytest.raises(ParameterError) as info:
        load_params(str(variant))
    msg = str(info.value)
    assert msg.startswith(str(path)), msg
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
    variant, path = _edit(tmp_path, pattern, repl)
    with pytest.raises(ParameterError) as info:
        load_params(str(variant))
    msg = str(info.value)
    assert msg.startswith(str(path)), msg
    # The range checks report "section: field must be ..." (not the dotted key).
    assert section in msg and field in msg, msg


def test_bogie_masses_must_add_up(tmp_path) -> None:
    variant, _ = _edit(tmp_path, r"^mass_kg = .*$", "mass_kg = 100000.0")
    with pytest.raises(ParameterError, match="bogie_mass_kg sums to 120000"):
        load_params(str(variant))


@pytest.mark.parametrize("which", ["variant", "base"])
def test_invalid_toml(tmp_path, which) -> None:
    variant, base = _copy(tmp_path)
    path = variant if which == "variant" else base
    path.write_text(path.read_text() + "\nthis is = = not toml\n")
    with pytest.raises(ParameterError) as info:
        load_params(str(variant))
    assert str(info.value).startswith(str(path))
    assert "not valid TOML" in str(info.value)


def test_missing_table_names_both_files(tmp_path) -> None:
    variant, base = _copy(tmp_path)
    src = base.read_text()
    base.write_text(src[: src.index("[resistance]")] + src[src.index("[rigging]") :])
    with pytest.raises(ParameterError, match=r"resistance: missing") as info:
        load_params(str(variant))
    assert str(variant) in str(info.value) and str(base) in str(info.value)


def test_table_where_a_value_is_expected(tmp_path) -> None:
    variant, base = _edit(tmp_path, r"^\[resistance\]$", "resistance = 3\n[x]")
    with pytest.raises(ParameterError) as info:
        load_params(str(variant))
    assert str(info.value).startswith(f"{base} (base of {variant})")
    assert "resistance" in str(info.value)


# --- one base, each variant's differences ------------------------------------------------


def test_variants_differ_only_in_name_and_masses() -> None:
    loaded, empty = load_params("loaded"), load_params("empty")
    same = {"name", "wagon", "source_path"}
    for f in dataclasses.fields(loaded):
        if f.name not in same:
            assert getattr(loaded, f.name) == getattr(empty, f.name), f.name
    keep = {"mass_kg", "bogie_mass_kg"}
    for f in dataclasses.fields(loaded.wagon):
        if f.name not in keep:
            assert getattr(loaded.wagon, f.name) == getattr(empty.wagon, f.name), f.name
    assert (loaded.name, empty.name) == ("sdggmrss-loaded", "sdggmrss-empty")
    # The base alone is no variant: it is not offered by name.
    with pytest.raises(ParameterError, match="known variants: empty, loaded$"):
        load_params("sdggmrss")


def test_a_variant_key_replaces_the_base_key_and_keeps_the_rest(tmp_path) -> None:
    variant, _ = _copy(tmp_path)
    variant.write_text(variant.read_text() + "\n[contact.dry]\nmu0 = 0.5\n")
    p = load_params(str(variant))
    assert p.contact.dry.mu0 == 0.5
    # The other Table 1 values of the dry set still come from the base.
    assert (p.contact.dry.k_a, p.contact.dry.k_s, p.contact.dry.a) == (0.6, 0.59, 0.43)
    assert p.contact.degraded.mu0 == 0.08


def test_unknown_key_in_the_variant_names_the_variant(tmp_path) -> None:
    variant, _ = _copy(tmp_path)
    variant.write_text(variant.read_text() + "colour = 1\n")
    with pytest.raises(ParameterError) as info:
        load_params(str(variant))
    msg = str(info.value)
    assert msg.startswith(f"{variant}: ") and "colour" in msg


@pytest.mark.parametrize(
    ("line", "words"),
    [
        ('base = "base/absent.toml"', ["base", "absent.toml", "not found"]),
        ("base = 3", ["base", "expected a file name"]),
    ],
)
def test_bad_base_reference_names_the_variant(tmp_path, line, words) -> None:
    variant, _ = _edit(tmp_path, r"^base = .*$", line)
    with pytest.raises(ParameterError) as info:
        load_params(str(variant))
    msg = str(info.value)
    assert msg.startswith(str(variant)) and "\n" not in msg
    for word in words:
        assert word in msg, (word, msg)


def test_a_base_cannot_have_a_base(tmp_path) -> None:
    variant, base = _copy(tmp_path)
    base.write_text('base = "other.toml"\n' + base.read_text())
    with pytest.raises(ParameterError, match="base of its own") as info:
        load_params(str(variant))
    assert str(info.value).startswith(str(base))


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

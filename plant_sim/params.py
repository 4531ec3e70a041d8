"""Wagon parameters: one TOML file per wagon variant, loaded into frozen dataclasses.

Every field carries its unit in its name (`_kg`, `_m`, `_bar_g` for gauge pressure,
`_bar_a` for absolute, `_dm3_s_bar` for ISO 6358 sonic conductance...). The source
or the reasoning for each value is written next to it in the TOML file. Validation
here checks ranges that make a simulation meaningless (negative masses, a critical
pressure ratio outside (0, 1)), not whether a value is realistic.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from can_dbc.topology import N_BOGIES as N_BOGIES
from can_dbc.topology import N_WHEELSETS as N_WHEELSETS
from plant_sim.errors import ParameterError
from plant_sim.tomlfields import from_table, read_toml

PARAMS_DIR = Path(__file__).with_name("params")

# The wagon's counts are the wire format's (one encoder per wheelset, one valve pair
# per bogie: can_dbc.topology); which bogie carries which wheelset is the wagon's.
BOGIE_OF_WHEELSET = (0, 0, 1, 1, 2, 2)
G_MPS2 = 9.80665  # standard gravity


def _positive(**values: float) -> None:
    for name, value in values.items():
        if not value > 0:
            raise ValueError(f"{name} must be > 0, got {value}")


@dataclass(frozen=True)
class WagonMass:
    """Masses and geometry of the rigid-body model (paper eq 1-3)."""

    mass_kg: float
    bogie_mass_kg: tuple[float, float, float]
    wheel_radius_m: float
    wheelset_inertia_kgm2: float
    wheelset_offset_m: tuple[float, float, float, float, float, float]

    def __post_init__(self) -> None:
        _positive(
            mass_kg=self.mass_kg,
            wheel_radius_m=self.wheel_radius_m,
            wheelset_inertia_kgm2=self.wheelset_inertia_kgm2,
        )
        for i, m in enumerate(self.bogie_mass_kg):
            _positive(**{f"bogie_mass_kg[{i}]": m})
        total = sum(self.bogie_mass_kg)
        if abs(total - self.mass_kg) > 1e-6 * self.mass_kg:
            raise ValueError(f"bogie_mass_kg sums to {total} kg but mass_kg is {self.mass_kg} kg")


@dataclass(frozen=True)
class Resistance:
    """Running resistance F_res = m (A + C v^2), paper eq (1)."""

    a_mps2: float
    c_per_m: float


@dataclass(frozen=True)
class BrakeRigging:
    """Braking torque T_b = i_tot * P_cyl (paper eq 4), P_cyl gauge, per wheelset."""

    i_tot_extremity_m3: float
    i_tot_middle_m3: float

    def __post_init__(self) -> None:
        _positive(i_tot_extremity_m3=self.i_tot_extremity_m3, i_tot_middle_m3=self.i_tot_middle_m3)


@dataclass(frozen=True)
class BrakePipe:
    """Main brake pipe (MBP) pressures and how fast a brake command moves it."""

    running_bar_g: float
    full_service_bar_g: float
    emergency_bar_g: float
    emergency_time_constant_s: float
    service_time_constant_s: float
    release_time_constant_s: float

    def __post_init__(self) -> None:
        if not self.running_bar_g > self.full_service_bar_g >= self.emergency_bar_g >= 0:
            raise ValueError(
                "need running_bar_g > full_service_bar_g >= emergency_bar_g >= 0, got "
                f"{self.running_bar_g}, {self.full_service_bar_g}, {self.emergency_bar_g}"
            )
        _positive(
            emergency_time_constant_s=self.emergency_time_constant_s,
            service_time_constant_s=self.service_time_constant_s,
            release_time_constant_s=self.release_time_constant_s,
        )


@dataclass(frozen=True)
class Regime:
    """Distributor fill and release times of one UIC regime (P or G)."""

    fill_time_s: float
    release_time_s: float

    def __post_init__(self) -> None:
        _positive(fill_time_s=self.fill_time_s, release_time_s=self.release_time_s)


@dataclass(frozen=True)
class Distributor:
    """Distributor + weighing valve: maps the MBP drop to the cylinder pressure target."""

    cylinder_max_bar_g: float
    weighing_full_mass_kg: float
    regime_p: Regime
    regime_g: Regime

    def __post_init__(self) -> None:
        _positive(
            cylinder_max_bar_g=self.cylinder_max_bar_g,
            weighing_full_mass_kg=self.weighing_full_mass_kg,
        )


@dataclass(frozen=True)
class AirSupply:
    """Auxiliary reservoirs (one per distributor) and cylinder volumes."""

    aux_reservoir_volume_l: tuple[float, float]
    aux_reservoir_initial_bar_g: float
    distributor_of_bogie: tuple[int, int, int]
    recharge_conductance_dm3_s_bar: float
    cylinder_volume_extremity_l: float
    cylinder_volume_middle_l: float
    atmosphere_bar_a: float
    temperature_k: float

    def __post_init__(self) -> None:
        for i, v in enumerate(self.aux_reservoir_volume_l):
            _positive(**{f"aux_reservoir_volume_l[{i}]": v})
        for i, d in enumerate(self.distributor_of_bogie):
            if d not in (0, 1):
                raise ValueError(f"distributor_of_bogie[{i}] must be 0 or 1, got {d}")
        _positive(
            cylinder_volume_extremity_l=self.cylinder_volume_extremity_l,
            cylinder_volume_middle_l=self.cylinder_volume_middle_l,
            atmosphere_bar_a=self.atmosphere_bar_a,
            temperature_k=self.temperature_k,
            recharge_conductance_dm3_s_bar=self.recharge_conductance_dm3_s_bar,
        )


@dataclass(frozen=True)
class WspValve:
    """One WSP ON/OFF valve: lag (eq 10) and its two flow descriptions."""

    time_constant_s: float
    sonic_conductance_dm3_s_bar: float
    critical_pressure_ratio: float
    discharge_coefficient: float
    orifice_area_mm2: float

    def __post_init__(self) -> None:
        _positive(
            time_constant_s=self.time_constant_s,
            sonic_conductance_dm3_s_bar=self.sonic_conductance_dm3_s_bar,
            discharge_coefficient=self.discharge_coefficient,
            orifice_area_mm2=self.orifice_area_mm2,
        )
        if not 0.0 < self.critical_pressure_ratio < 1.0:
            raise ValueError(
                f"critical_pressure_ratio must be in (0, 1), got {self.critical_pressure_ratio}"
            )


@dataclass(frozen=True)
class WspValves:
    no: WspValve
    nc: WspValve


@dataclass(frozen=True)
class PolachSet:
    """One Polach parameter set (paper Table 1)."""

    mu0: float
    k_a: float
    k_s: float
    a: float
    b_s_per_m: float

    def __post_init__(self) -> None:
        _positive(mu0=self.mu0, k_a=self.k_a, k_s=self.k_s)
        if not 0.0 <= self.a <= 1.0:
            raise ValueError(f"a must be in [0, 1], got {self.a}")


@dataclass(frozen=True)
class Contact:
    """Wheel-rail contact: Hertz ellipse, Kalker coefficient, Polach sets."""

    shear_modulus_pa: float
    kalker_c11: float
    semi_axis_a_ref_m: float
    semi_axis_b_ref_m: float
    wheel_load_ref_n: float
    creep_regularisation_speed_mps: float
    dry: PolachSet
    degraded: PolachSet

    def __post_init__(self) -> None:
        _positive(
            shear_modulus_pa=self.shear_modulus_pa,
            kalker_c11=self.kalker_c11,
            semi_axis_a_ref_m=self.semi_axis_a_ref_m,
            semi_axis_b_ref_m=self.semi_axis_b_ref_m,
            wheel_load_ref_n=self.wheel_load_ref_n,
            creep_regularisation_speed_mps=self.creep_regularisation_speed_mps,
        )


@dataclass(frozen=True)
class WagonParams:
    """All parameters of one wagon variant."""

    name: str
    wagon: WagonMass
    resistance: Resistance
    rigging: BrakeRigging
    brake_pipe: BrakePipe
    distributor: Distributor
    air: AirSupply
    wsp_valve: WspValves
    contact: Contact
    source_path: str = ""

    def polach(self, condition: str) -> PolachSet:
        if condition == "dry":
            return self.contact.dry
        if condition == "degraded":
            return self.contact.degraded
        raise ParameterError(f"unknown adhesion condition {condition!r}; use 'dry' or 'degraded'")

    def i_tot_m3(self, wheelset: int) -> float:
        """Torque per gauge pressure of one wheelset's brake (eq 4)."""
        if BOGIE_OF_WHEELSET[wheelset] == 1:
            return self.rigging.i_tot_middle_m3
        return self.rigging.i_tot_extremity_m3

    def bogie_cylinder_volume_m3(self, bogie: int) -> float:
        """Volume behind one WSP valve pair: two cylinders on an extremity bogie."""
        if bogie == 1:
            return self.air.cylinder_volume_middle_l * 1e-3
        return 2.0 * self.air.cylinder_volume_extremity_l * 1e-3


def resolve_params_path(name_or_path: str) -> Path:
    """A bare name ('loaded') means plant_sim/params/NAME.toml; anything else is a path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or "/" in name_or_path:
        return p
    return PARAMS_DIR / f"{name_or_path}.toml"


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """`base` with `over`'s keys added or replacing, tables merged key by key."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _holds(table: dict[str, Any], dotted: str) -> bool:
    """Whether `table` has the key (or sub-table) at the dotted path `dotted`."""
    node: Any = table
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


def _culprit(msg: str, variant: dict[str, Any], base: dict[str, Any]) -> str:
    """Which file a loader error is about: "variant", "base" or "" (neither holds it).

    The message starts with the dotted key, or with the table then the field
    ("wagon.mass_kg: ...", "wagon: mass_kg must be ...", "wagon: unknown key(s)
    colour; ..."); array indices are dropped.
    """
    head, _, rest = msg.partition(": ")
    head = re.sub(r"\[\d+\]", "", head)
    unknown = re.match(r"unknown key\(s\) ([^;]*);", rest)
    fields = unknown.group(1).split(", ") if unknown else [rest.split(" ", 1)[0]]
    candidates = [f"{head}.{f}" if head else f for f in fields] + [head]
    for dotted in (re.sub(r"\[\d+\]", "", c) for c in candidates if c):
        if _holds(variant, dotted):
            return "variant"
        if _holds(base, dotted):
            return "base"
    return ""


def _read(path: Path) -> tuple[dict[str, Any], Path | None, dict[str, Any]]:
    """The variant's table, its base file (None without one) and the base's table."""
    table = dict(read_toml(path, ParameterError))
    table.pop("source_path", None)
    ref = table.pop("base", None)
    if ref is None:
        return table, None, {}
    if not isinstance(ref, str) or not ref.endswith(".toml"):
        raise ParameterError(f'{path}: base: expected a file name such as "base/NAME.toml"')
    base_path = path.parent / ref
    if not base_path.is_file():
        raise ParameterError(f"{path}: base: {base_path} not found (relative to {path.parent})")
    base = dict(read_toml(base_path, ParameterError))
    if "base" in base:
        raise ParameterError(f"{base_path}: base: a base file cannot have a base of its own")
    return table, base_path, base


def load_params(name_or_path: str) -> WagonParams:
    """Load and validate a wagon parameter file. Raises ParameterError.

    A file may name a `base` file (relative to itself): the base's tables are read
    first and the file's keys added or replacing them, so that variants of one wagon
    hold only what differs. An error names the file that holds the offending key (the
    variant, or the base "of" the variant), or both when the key is missing.
    """
    path = resolve_params_path(name_or_path)
    if not path.exists():
        known = ", ".join(sorted(p.stem for p in PARAMS_DIR.glob("*.toml")))
        raise ParameterError(f"{path}: no such parameter file; known variants: {known}")
    table, base_path, base = _read(path)
    try:
        params = from_table(WagonParams, _merge(base, table), "", ParameterError)
    except ParameterError as exc:
        msg = str(exc)
        if base_path is None or _culprit(msg, table, base) == "variant":
            where = f"{path}"
        elif _culprit(msg, table, base) == "base":
            where = f"{base_path} (base of {path})"
        else:
            where = f"{path} (or its base {base_path})"
        raise ParameterError(f"{where}: {msg}") from None
    return WagonParams(**{**params.__dict__, "source_path": str(path)})


def params_at_payload(
    empty: WagonParams, loaded: WagonParams, payload_fraction: float
) -> WagonParams:
    """The wagon carrying `payload_fraction` (0 = tare, 1 = full) of its payload.

    Every number that differs between the empty and the loaded set (the masses, the
    bogie masses that set the weighing valve's limit, anything else a variant makes
    load-dependent) is interpolated linearly: the payload is freight spread evenly,
    so mass and bogie loads grow in proportion to it, and the weighing valve (Figure
    3) and the Hertz contact follow from the masses as they do for the two files.
    Numbers the two sets share are taken as they are; a non-number that differs
    (other than the name) cannot be interpolated and raises ParameterError. 0 and 1
    return `empty` and `loaded` themselves.
    """
    import dataclasses  # local: this is the only function of the module that walks fields

    f = float(payload_fraction)
    if not 0.0 <= f <= 1.0:
        raise ParameterError(f"payload fraction must be in 0..1, got {payload_fraction}")
    if f == 0.0:
        return empty
    if f == 1.0:
        return loaded

    def mix(a: object, b: object, where: str) -> object:
        if a == b:
            return a
        if dataclasses.is_dataclass(a) and not isinstance(a, type):
            return type(a)(
                **{
                    fl.name: mix(getattr(a, fl.name), getattr(b, fl.name), f"{where}.{fl.name}")
                    for fl in dataclasses.fields(a)
                }
            )
        if isinstance(a, tuple) and isinstance(b, tuple) and len(a) == len(b):
            pairs = enumerate(zip(a, b, strict=True))
            return tuple(mix(x, y, f"{where}[{i}]") for i, (x, y) in pairs)
        if isinstance(a, float) and isinstance(b, float):
            return a + (b - a) * f
        raise ParameterError(
            f"{where.lstrip('.')} differs between {empty.source_path or empty.name} and "
            f"{loaded.source_path or loaded.name} and is not a number: cannot interpolate"
        )

    body = {
        fl.name: mix(getattr(empty, fl.name), getattr(loaded, fl.name), f".{fl.name}")
        for fl in dataclasses.fields(WagonParams)
        if fl.name not in ("name", "source_path")
    }
    return WagonParams(
        name=f"{loaded.name}-payload-{f:g}",
        source_path=f"{empty.source_path or empty.name} .. {loaded.source_path or loaded.name}"
        f" at payload {f:g}",
        **body,  # type: ignore[arg-type]
    )

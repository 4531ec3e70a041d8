"""Scenario files (TOML, in plant_sim/scenarios/): what one braking run is.

A scenario names the wagon parameter file, the initial speed, the adhesion (one
condition or a profile along the track), the brake command, the encoders, and
how the run is integrated and ended.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from can_dbc.topology import SYNC_PERIOD_S
from plant_sim.errors import ScenarioError
from plant_sim.params import PolachSet
from plant_sim.tomlfields import from_table, read_toml

SCENARIO_DIR = Path(__file__).with_name("scenarios")
CONDITIONS = ("dry", "degraded")
BRAKE_COMMANDS = ("emergency", "full_service", "profile", "none")
FLOW_MODELS = ("iso6358", "orifice")
REGIMES = ("P", "G")


@dataclass(frozen=True)
class AdhesionStretch:
    """From `from_m` metres of track (measured from the leading wheelset's position
    at t = 0) onwards, the rail is `condition`."""

    from_m: float
    condition: str

    def __post_init__(self) -> None:
        if self.condition not in CONDITIONS:
            raise ValueError(f"condition {self.condition!r} unknown; use one of {CONDITIONS}")
        if self.from_m < 0:
            raise ValueError(f"from_m must be >= 0, got {self.from_m}")


@dataclass(frozen=True)
class Adhesion:
    """`mu0_scale` multiplies the Polach mu0 of every condition (adhesion levels below
    and between Table 1's sets): the rest of each set (k_a, k_s, A, B) and the contact
    stiffness stay, so the creep-force curve keeps its initial slope and saturates at
    `mu0_scale` times the set's force, at a proportionally smaller creep."""

    condition: str = ""
    profile: tuple[AdhesionStretch, ...] = ()
    mu0_scale: float = 1.0

    def __post_init__(self) -> None:
        if not 0.05 <= self.mu0_scale <= 2.0:
            raise ValueError(f"mu0_scale must be in 0.05..2.0, got {self.mu0_scale}")
        if bool(self.condition) == bool(self.profile):
            raise ValueError("give exactly one of condition = 'dry'|'degraded' or profile = [...]")
        if self.condition and self.condition not in CONDITIONS:
            raise ValueError(f"condition {self.condition!r} unknown; use one of {CONDITIONS}")
        if self.profile:
            starts = [s.from_m for s in self.profile]
            if starts[0] != 0.0:
                raise ValueError("profile must start with a stretch from_m = 0")
            if starts != sorted(starts) or len(set(starts)) != len(starts):
                raise ValueError("profile stretches must have increasing from_m")

    def stretches(self) -> tuple[AdhesionStretch, ...]:
        if self.profile:
            return self.profile
        return (AdhesionStretch(0.0, self.condition),)

    def scaled(self, polach: PolachSet) -> PolachSet:
        """A Table 1 set as this rail presents it (mu0 times `mu0_scale`)."""
        if self.mu0_scale == 1.0:
            return polach
        return dataclasses.replace(polach, mu0=polach.mu0 * self.mu0_scale)


@dataclass(frozen=True)
class BrakeCommand:
    """The MBP command: `emergency` (vent to 0 bar), `full_service` (3.5 bar), or a
    `profile` of [time_s, mbp_bar_g] points, linearly interpolated, held after the
    last; `none` keeps the running pressure. `regime` is the distributor's P or G."""

    command: str
    start_s: float = 1.0
    regime: str = "P"
    profile: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        if self.command not in BRAKE_COMMANDS:
            raise ValueError(f"command {self.command!r} unknown; use one of {BRAKE_COMMANDS}")
        if self.regime not in REGIMES:
            raise ValueError(f"regime {self.regime!r} unknown; use 'P' or 'G'")
        if self.start_s < 0:
            raise ValueError(f"start_s must be >= 0, got {self.start_s}")
        if self.command == "profile":
            if len(self.profile) < 1:
                raise ValueError("command 'profile' needs profile = [[t_s, mbp_bar_g], ...]")
            times = [t for t, _ in self.profile]
            if times != sorted(times):
                raise ValueError("profile times must be increasing")
            for t, p in self.profile:
                if not 0.0 <= p <= 10.0:
                    raise ValueError(f"profile pressure {p} bar at t={t} s outside 0..10 bar")


@dataclass(frozen=True)
class Encoders:
    """The six emulated encoders: their wheels, pulse wheels and clocks."""

    pulses_per_rev: int = 100
    wheel_radius_m: tuple[float, float, float, float, float, float] = (0.46,) * 6
    sample_period_s: float = 0.01
    count_offset: tuple[int, int, int, int, int, int] = (0, 700, 1400, 2100, 2800, 3500)
    clock_offset_us: tuple[int, int, int, int, int, int] = (
        0,
        123_457,
        456_789,
        789_013,
        901_235,
        1_000_000,
    )
    clock_drift_ppm: tuple[float, float, float, float, float, float] = (
        0.0,
        20.0,
        -15.0,
        5.0,
        -30.0,
        10.0,
    )

    def __post_init__(self) -> None:
        if not 1 <= self.pulses_per_rev <= 2000:
            raise ValueError(f"pulses_per_rev must be 1..2000, got {self.pulses_per_rev}")
        for i, r in enumerate(self.wheel_radius_m):
            if not 0.3 <= r <= 0.6:
                raise ValueError(f"wheel_radius_m[{i}] = {r} m outside 0.3..0.6 m")
        if not 0.0 < self.sample_period_s <= 0.1:
            raise ValueError(f"sample_period_s must be in (0, 0.1], got {self.sample_period_s}")
        for i, d in enumerate(self.clock_drift_ppm):
            if abs(d) > 1000:
                raise ValueError(f"clock_drift_ppm[{i}] = {d} beyond +-1000 ppm")


@dataclass(frozen=True)
class RunSettings:
    time_step_s: float = 0.01
    max_time_s: float = 300.0
    valve_latency_s: float = 0.01
    flow_model: str = "iso6358"
    record_period_s: float = 0.01

    def __post_init__(self) -> None:
        if self.flow_model not in FLOW_MODELS:
            raise ValueError(f"flow_model {self.flow_model!r} unknown; use one of {FLOW_MODELS}")
        if not 0.0 < self.time_step_s <= 0.01:
            raise ValueError(f"time_step_s must be in (0, 0.01] s, got {self.time_step_s}")
        if self.max_time_s <= 0:
            raise ValueError(f"max_time_s must be > 0, got {self.max_time_s}")
        if self.valve_latency_s < 0:
            raise ValueError(f"valve_latency_s must be >= 0, got {self.valve_latency_s}")


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    wagon: str
    initial_speed_kmh: float
    adhesion: Adhesion
    brake: BrakeCommand
    encoders: Encoders = field(default_factory=Encoders)
    run: RunSettings = field(default_factory=RunSettings)
    source_path: str = ""

    def __post_init__(self) -> None:
        if not 0.0 < self.initial_speed_kmh <= 160.0:
            raise ValueError(f"initial_speed_kmh must be in (0, 160], got {self.initial_speed_kmh}")
        h = self.run.time_step_s
        for key, period in (
            ("encoders.sample_period_s", self.encoders.sample_period_s),
            ("run.valve_latency_s", self.run.valve_latency_s),
            ("run.record_period_s", self.run.record_period_s),
            (f"controller tick {SYNC_PERIOD_S} s", SYNC_PERIOD_S),
        ):
            n = period / h
            if abs(n - round(n)) > 1e-6:
                raise ValueError(
                    f"{key} = {period} s is not a whole number of time steps "
                    f"(run.time_step_s = {h} s); choose a step that divides it"
                )

    @property
    def initial_speed_mps(self) -> float:
        return self.initial_speed_kmh / 3.6


def resolve_scenario_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or "/" in name_or_path:
        return p
    return SCENARIO_DIR / f"{name_or_path}.toml"


def list_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load_scenario(name_or_path: str, **overrides: float | str) -> Scenario:
    """Load a scenario by name (plant_sim/scenarios/NAME.toml) or path. Raises ScenarioError.

    `overrides` replace keys of the [run] table (e.g. time_step_s=0.0025).
    """
    path = resolve_scenario_path(name_or_path)
    if not path.exists():
        raise ScenarioError(
            f"{path}: no such scenario; known scenarios: {', '.join(list_scenarios())}"
        )
    table = dict(read_toml(path, ScenarioError))
    table.pop("source_path", None)
    if overrides:
        run = dict(table.get("run", {}))
        run.update(overrides)
        table["run"] = run
    try:
        sc = from_table(Scenario, table, "", ScenarioError)
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    return Scenario(**{**sc.__dict__, "source_path": str(path)})

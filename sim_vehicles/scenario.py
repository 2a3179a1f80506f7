"""Scenarios: how a trial's initial configuration is drawn and how the enemy attacks.

A scenario is a YAML file loaded into the frozen dataclasses below. Shipped scenarios live in
``sim_vehicles/scenarios/NAME.yaml``; ``load_scenario`` takes a name or a path.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from sim_vehicles.config import from_mapping, load_yaml
from sim_vehicles.errors import ConfigError
from sim_vehicles.params import WorldParams

PROB = {"range": (0.0, 1.0)}


def _check_interval(value: tuple, where: str, name: str) -> None:
    if value[0] > value[1]:
        raise ConfigError(f"{where}{name}: lower bound {value[0]} is above upper bound {value[1]}")


@dataclass(frozen=True, kw_only=True)
class AllySpec:
    """Ally drones: count and spawn, drawn uniformly in the given intervals."""

    count: tuple[int, int] = field(default=(3, 6), metadata={"range": (1, 1000)})
    """Number of ally drones, drawn uniformly in [lo, hi]."""
    spawn_radius_m: tuple[float, float] = field(default=(0.0, 300.0), metadata={"range": (0.0, None)})
    """Distance of the spawn point from the ally GCS."""

    def validate(self, where: str = "") -> None:
        p = f"{where}." if where else ""
        _check_interval(self.count, p, "count")
        _check_interval(self.spawn_radius_m, p, "spawn_radius_m")


@dataclass(frozen=True, kw_only=True)
class DecoySpec:
    """The decoy plan: a few enemies near the area draw the allies away from the real threat."""

    count: int = field(default=2, metadata={"range": (0, 1000)})
    """How many of the enemies are decoys (the rest are real threats)."""
    distance_m: float = field(default=550.0, metadata={"range": (0.0, None)})
    """Spawn distance of the decoys from the restricted area."""
    standoff_m: float = field(default=350.0, metadata={"range": (0.0, None)})
    """Decoys approach to this distance from the area, then loiter."""
    evade_range_m: float = field(default=250.0, metadata={"range": (0.0, None)})
    """A decoy flees straight away from the nearest ally closer than this."""
    speed_m_s: float = field(default=10.0, metadata={"range": (0.0, None)})
    """Decoy speed (as fast as the allies: a pursuer never closes the gap)."""
    payload: int = field(default=1, metadata={"range": (0, 3)})
    """Decoys' payload class (1: unknown)."""
    threat_distance_m: float = field(default=1400.0, metadata={"range": (0.0, None)})
    """Spawn distance of the real threats, on the side opposite the decoys."""
    threat_payload: int = field(default=3, metadata={"range": (0, 3)})
    """Real threats' payload class (3: dangerous)."""


@dataclass(frozen=True, kw_only=True)
class DecoyFamily:
    """A family of decoy attacks (``plan: decoy-family``): every trial draws its own attack from
    these intervals (uniformly; counts and payloads as integers), seeded by the trial's seed, so
    that training seeds and held-out evaluation seeds give different attacks. The enemy count is
    the decoys' plus the threats' (``EnemySpec.count`` is not read). The decoys share a side of the
    area; the threats come from around the opposite side."""

    decoys: tuple[int, int] = field(default=(1, 3), metadata={"range": (1, 100)})
    """Number of decoys."""
    threats: tuple[int, int] = field(default=(1, 2), metadata={"range": (1, 100)})
    """Number of real threats."""
    decoy_spread_rad: tuple[float, float] = field(default=(0.0, 2.0), metadata={"range": (0.0, 2 * math.pi)})
    """Spread of the decoys' bearings about their side (each decoy within +-spread/2 of it)."""
    standoff_m: tuple[float, float] = field(default=(250.0, 450.0), metadata={"range": (0.0, None)})
    """The decoys' loiter radius about the area (one per trial)."""
    decoy_gap_m: tuple[float, float] = field(default=(150.0, 300.0), metadata={"range": (0.0, None)})
    """Decoys spawn this far beyond their loiter radius."""
    evade_range_m: tuple[float, float] = field(default=(200.0, 300.0), metadata={"range": (0.0, None)})
    """A decoy flees the nearest ally closer than this (one per trial)."""
    decoy_speed_m_s: tuple[float, float] = field(default=(8.0, 9.5), metadata={"range": (0.0, None)})
    """Decoy speed (per decoy; the allies fly 10 m/s)."""
    decoy_payload: tuple[int, int] = field(default=(0, 1), metadata={"range": (0, 3)})
    """Decoys' payload class (per decoy)."""
    threat_offset_rad: tuple[float, float] = field(default=(-1.2, 1.2), metadata={"range": (-math.pi, math.pi)})
    """Each threat's bearing from the side opposite the decoys."""
    threat_distance_m: tuple[float, float] = field(default=(1100.0, 1800.0), metadata={"range": (0.0, None)})
    """Spawn distance of the threats from the area."""
    threat_speed_m_s: tuple[float, float] = field(default=(4.0, 7.0), metadata={"range": (0.0, None)})
    """Threat speed (per threat)."""
    threat_delay_s: tuple[float, float] = field(default=(0.0, 120.0), metadata={"range": (0.0, None)})
    """Launch delay of each threat (the decoys launch at once)."""
    threat_payload: tuple[int, int] = field(default=(2, 3), metadata={"range": (0, 3)})
    """Threats' payload class (per threat)."""

    def validate(self, where: str = "") -> None:
        p = f"{where}." if where else ""
        for f_ in fields(self):
            _check_interval(getattr(self, f_.name), p, f_.name)


@dataclass(frozen=True, kw_only=True)
class EnemySpec:
    """Enemy drones: count, spawn, speed, payload, control, and the attack plan."""

    count: tuple[int, int] = field(default=(1, 5), metadata={"range": (1, 10000)})
    """Number of enemy drones, drawn uniformly in [lo, hi]."""
    spawn_distance_m: tuple[float, float] = field(default=(1500.0, 2500.0), metadata={"range": (0.0, None)})
    """Distance of the spawn point from the restricted area's centre."""
    spawn_bearing_rad: tuple[float, float] = field(
        default=(-math.pi, math.pi), metadata={"range": (-2 * math.pi, 2 * math.pi)}
    )
    """Bearing of the spawn point seen from the restricted area (0 = +x, counter-clockwise)."""
    speed_m_s: tuple[float, float] = field(default=(3.0, 6.0), metadata={"range": (0.0, None)})
    """Enemy speed, drawn per enemy."""
    payload_probs: tuple[float, float, float, float] = field(default=(0.1, 0.2, 0.3, 0.4), metadata=PROB)
    """Probabilities of the payload classes 0 safe, 1 unknown, 2 moderate, 3 dangerous."""
    gcs_controlled_prob: float = field(default=0.5, metadata=PROB)
    """Probability that an enemy is flown by its GCS (g = 1) rather than pre-programmed."""
    n_gcs: int = field(default=2, metadata={"range": (1, 100)})
    """Number of enemy GCSs."""
    gcs_distance_m: tuple[float, float] = field(default=(1500.0, 2500.0), metadata={"range": (0.0, None)})
    """Distance of each enemy GCS from the restricted area."""
    spoof_immune_prob: float = field(default=0.0, metadata=PROB)
    """Probability that an enemy ignores GPS spoofing (inertial navigation). 0 in the paper."""
    plan: Literal["direct", "staggered", "decoy", "decoy-family"] = "direct"
    """Attack plan: all at once, staggered launch times, a decoy attack, or one of a family of them (``family``)."""
    stagger_ticks: tuple[int, int] = field(default=(0, 300), metadata={"range": (0, None)})
    """Launch delay interval for the staggered plan."""
    weave_rad: float = field(default=0.0, metadata={"range": (0.0, 1.2)})
    """Manoeuvring threats: amplitude of a sinusoidal weave of their heading about the course to the area (0: straight)."""
    weave_period_s: float = field(default=60.0, metadata={"range": (1.0, None)})
    """Period of that weave (each enemy has its own phase)."""
    decoy: DecoySpec = DecoySpec()
    family: DecoyFamily = DecoyFamily()
    """The decoy attacks that ``plan: decoy-family`` draws from."""

    def validate(self, where: str = "") -> None:
        p = f"{where}." if where else ""
        for name in ("count", "spawn_distance_m", "spawn_bearing_rad", "speed_m_s", "gcs_distance_m", "stagger_ticks"):
            _check_interval(getattr(self, name), p, name)
        if abs(sum(self.payload_probs) - 1.0) > 1e-6:
            raise ConfigError(f"{p}payload_probs: must sum to 1, sums to {sum(self.payload_probs):g}")
        if self.plan == "decoy" and self.decoy.count >= self.count[0]:
            raise ConfigError(
                f"{p}decoy.count: {self.decoy.count} decoys leave no real threat among {self.count[0]} enemies"
            )


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A named scenario: world parameters, allies, enemies."""

    name: str = "custom"
    description: str = ""
    params: WorldParams = WorldParams()
    allies: AllySpec = AllySpec()
    enemies: EnemySpec = EnemySpec()


SCENARIO_NAMES = ("default", "decoy", "overloaded", "contested", "decoy-family", "saturation")


def scenario_from_mapping(data: Mapping[str, Any], source: str = "<mapping>") -> Scenario:
    """Validate a scenario mapping; errors name ``source`` and the key."""
    try:
        return from_mapping(Scenario, data)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name or a scenario YAML file by path."""
    text = str(name_or_path)
    if text in SCENARIO_NAMES:
        ref = resources.files("sim_vehicles") / "scenarios" / f"{text}.yaml"
        with resources.as_file(ref) as path:
            data = load_yaml(path)
        source = f"scenario {text}"
    else:
        path = Path(text)
        if not path.exists():
            raise ConfigError(f"scenario {text!r}: no such file, and not one of {', '.join(SCENARIO_NAMES)}")
        data = load_yaml(path)
        source = str(path)
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: expected a mapping at the top level")
    data = dict(data)
    data.setdefault("name", text if text in SCENARIO_NAMES else Path(text).stem)
    return scenario_from_mapping(data, source)


def scenario_text(scenario: Scenario) -> str:
    """The scenario as compact JSON: every field, exactly (floats round-trip), ASCII; what the
    swarm announces on the link so that a ground station needs no copy of the file."""
    return json.dumps(asdict(scenario), sort_keys=True, separators=(",", ":"))


def scenario_from_text(text: str, source: str = "<text>") -> Scenario:
    """The inverse of ``scenario_text`` (validated like a YAML file; errors name ``source``)."""
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise ConfigError(f"{source}: not a scenario ({exc})") from None
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: expected a mapping at the top level")
    return scenario_from_mapping(data, source)

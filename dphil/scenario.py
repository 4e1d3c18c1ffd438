"""A run's complete parameter set, loaded from a TOML scenario file (scenarios/*.toml).

Every number of a run is in one of these frozen dataclasses; the scenario file sets them, command
line overrides (``--set controller.k_v=[0.3,0.3,0.3]``) patch them, and an unknown key or a bad
value is an error naming the file and the key.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dphil.canbus.faults import FaultParams
from dphil.config import ConfigError, apply_override, from_mapping, parse_override, to_dict
from dphil.control.backstepping import ControllerParams
from dphil.control.observer import ObserverParams
from dphil.control.triggers import TriggerParams
from dphil.model.environment import EnvironmentParams
from dphil.model.ship import ShipParams
from dphil.model.thrusters import ThrusterParams


@dataclass(frozen=True)
class RunParams:
    """Time grid, set point and initial state of a run."""

    duration_s: float = 300.0
    dt_s: float = 0.01  # fixed step of the paper
    seed: int = 1
    eta_d: tuple[float, float, float] = (10.0, 10.0, 140.0)  # m, m, deg
    eta0: tuple[float, float, float] = (0.0, 0.0, 156.0)  # m, m, deg
    nu0: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s, m/s, deg/s

    def __post_init__(self) -> None:
        if self.dt_s <= 0.0 or self.duration_s <= 0.0:
            raise ValueError("duration_s and dt_s must be > 0")

    @property
    def n_steps(self) -> int:
        """Number of integration steps."""
        return round(self.duration_s / self.dt_s)


@dataclass(frozen=True)
class ProtocolParams:
    """Traffic other than the self-triggered commands: measurement, feedback, heartbeats."""

    measurement_period_s: float = 0.01  # position/heading reference rate (every step)
    feedback_deadband_n: float = 100.0  # ECU reports thrust when it moved more than this
    feedback_period_s: float = 1.0  # and at least this often
    heartbeat_period_s: float = 1.0  # CANopen producer heartbeat time (0x1017)


@dataclass(frozen=True)
class WatchdogParams:
    """Liveness bounds and the reactions to a lost node (issue 5; DNV-ST-0373 failure modes)."""

    controller_timeout_s: float = 2.5  # ECU: no heartbeat or command from the controller
    failsafe_hold_s: float = 2.0  # ECU in failsafe: hold the last pitch this long
    failsafe_ramp_per_s: float = 0.2  # then ramp the pitch ratio to zero at this rate
    feedback_timeout_s: float = 2.5  # controller: no feedback from an ECU -> thruster failed
    measurement_timeout_s: float = 0.1  # controller: position/heading older than this is stale
    thrust_timeout_s: float = 2.5  # plant: a thruster silent this long produces no thrust

    def __post_init__(self) -> None:
        for name in ("controller_timeout_s", "feedback_timeout_s", "measurement_timeout_s",
                     "thrust_timeout_s", "failsafe_ramp_per_s"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0")
        if self.failsafe_hold_s < 0.0:
            raise ValueError("failsafe_hold_s must be >= 0")


@dataclass(frozen=True)
class Scenario:
    """Everything a run needs."""

    name: str = "paper"
    description: str = ""
    run: RunParams = field(default_factory=RunParams)
    ship: ShipParams = field(default_factory=ShipParams)
    thrusters: tuple[ThrusterParams, ...] = ()
    observer: ObserverParams = field(default_factory=ObserverParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    trigger: TriggerParams = field(default_factory=TriggerParams)
    environment: EnvironmentParams = field(default_factory=EnvironmentParams)
    protocol: ProtocolParams = field(default_factory=ProtocolParams)
    watchdog: WatchdogParams = field(default_factory=WatchdogParams)
    faults: FaultParams = field(default_factory=FaultParams)  # HIL runs only (bus wrappers)

    def __post_init__(self) -> None:
        kinds = [t.kind for t in self.thrusters]
        if len(self.thrusters) != 6 or kinds.count("azimuth") != 1 or kinds[5] != "azimuth":
            raise ValueError(
                "thrusters: need 6 thrusters, No.6 the only azimuth (channels p1..p6, beta6)"
            )


def scenario_dir() -> Path:
    """Where the packaged scenarios live (top-level scenarios/, or the installed copy)."""
    here = Path(__file__).resolve().parent
    for cand in (here / "data", here.parent / "scenarios"):
        if (cand / "paper.toml").exists():
            return cand
    return here / "data"


def scenario_path(name_or_path: str) -> Path:
    """Resolve a scenario name (``paper``) or a path to a TOML file."""
    p = Path(name_or_path)
    if p.suffix in (".toml", ".json") or p.is_file():
        if not p.is_file():
            raise ConfigError(f"scenario file {p} does not exist")
        return p
    cand = scenario_dir() / f"{name_or_path}.toml"
    if not cand.exists():
        known = sorted(x.stem for x in scenario_dir().glob("*.toml"))
        raise ConfigError(f"unknown scenario {name_or_path!r} (known: {', '.join(known)})")
    return cand


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """Tables merge key by key; any other value (arrays included) replaces the base's."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _read(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A scenario file as a dict, with ``extends = "paper"`` (or a path) resolved."""
    data: dict[str, Any]
    if path.suffix == ".json":  # a resolved scenario written by save_scenario
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path}: {exc}") from None
    else:
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: {exc}") from None
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ConfigError(f"{path}: extends: expected a scenario name or file, got {parent!r}")
    base_path = scenario_path(str(path.parent / parent) if parent.endswith(".toml") else parent)
    if base_path.resolve() in seen:
        raise ConfigError(f"{path}: extends: {parent!r} extends itself")
    base = _read(base_path, (*seen, path.resolve()))
    base.pop("name", None)  # a child is named after its own file unless it says otherwise
    return _merge(base, data)


def load_scenario(name_or_path: str = "paper", overrides: list[str] | None = None) -> Scenario:
    """Load a scenario file, apply ``KEY=VALUE`` overrides, validate into a :class:`Scenario`.

    A file may start from another with ``extends = "paper"``: its tables are merged into the
    base's key by key, other values (arrays of thrusters included) replace the base's.
    """
    path = scenario_path(name_or_path)
    data = _read(path, (path.resolve(),))
    for text in overrides or []:
        keys, value = parse_override(text)
        apply_override(data, keys, value)
    data.setdefault("name", path.stem)
    return from_mapping(Scenario, data, str(path))


def save_scenario(sc: Scenario, path: Path) -> Path:
    """Write the fully resolved scenario as JSON (loadable by :func:`load_scenario`): what the
    node processes of one run read, so that all of them run exactly the same parameters."""
    path.write_text(json.dumps(to_dict(sc), indent=1) + "\n")
    return path

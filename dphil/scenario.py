"""A run's complete parameter set, loaded from a TOML scenario file (scenarios/*.toml).

Every number of a run is in one of these frozen dataclasses; the scenario file sets them, command
line overrides (``--set controller.k_v=[0.3,0.3,0.3]``) patch them, and an unknown key or a bad
value is an error naming the file and the key.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from dphil.canbus.faultspec import FaultParams
from dphil.config import (
    ConfigError,
    FieldError,
    apply_override,
    from_mapping,
    parse_override,
    require,
    to_dict,
)
from dphil.control.backstepping import ControllerParams
from dphil.control.dp_filter import FilterParams, check_error_decay, sampled_radius
from dphil.control.observer import ObserverParams
from dphil.control.triggers import TriggerParams
from dphil.model.environment import EnvironmentParams
from dphil.model.events import Event, check_events, parse_events
from dphil.model.schedule import EventSchedule
from dphil.model.sensors import SensorParams, check_fix_rate
from dphil.model.ship import ShipParams
from dphil.model.thrusters import ThrusterParams

# Bounds of a run where the paper is silent (it runs 300 s at a fixed 0.01-s step); the reasons
# are in docs/paper-notes.md, section 12.
DT_MIN_S = 1e-4  #: shortest step: 100x finer than the paper's
DT_MAX_S = 1.0  #: longest step (the observer and adaptation gains may demand a shorter one)
MAX_STEPS = 10_000_000  #: longest run in steps: ~0.66 kB of spooled traces per step, ~6.6 GB
FILTER_TIME_CONSTANT_MAX_S = 100.0  #: slowest error decay of the DP filter at the fix rate
SEED_LIMIT = 2**32  #: seeds are 0 <= seed < 2**32 (numpy's 32-bit seed words; one per run)
POSITION_LIMIT_M = 1e6  #: |x|, |y| of eta_d and eta0
HEADING_LIMIT_DEG = 360.0  #: |psi| of eta_d and eta0
SPEED_LIMIT_MPS = 50.0  #: |u|, |v| of nu0 (faster than any ship)
YAW_RATE_LIMIT_DEG_S = 90.0  #: |r| of nu0
TIME_LIMIT_S = 1e6  #: periods and timeouts: 11.6 days, longer than any run (1e7 steps of 0.01 s)
FORCE_LIMIT_N = 1e9  #: a force bound beyond any thruster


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
        require(self, "duration_s", lambda x: x > 0.0, "must be a finite number > 0 s")
        require(self, "dt_s", lambda x: DT_MIN_S <= x <= DT_MAX_S,
                f"must be in [{DT_MIN_S:g}, {DT_MAX_S:g}] s (the paper's step is 0.01 s)")
        require(self, "seed", lambda x: 0 <= x < SEED_LIMIT,
                "must be an integer with 0 <= seed < 2**32 (numpy's seed range)")
        steps = self.duration_s / self.dt_s
        if steps > MAX_STEPS:
            raise FieldError("duration_s", self.duration_s,
                             f"gives {steps:.3g} steps of dt_s = {self.dt_s:g} s; at most "
                             f"{MAX_STEPS:,} steps (duration_s / dt_s) are allowed (each step "
                             "spools ~0.66 kB of traces: ~6.6 GB at the bound)")
        if self.n_steps < 2:
            raise FieldError("dt_s", self.dt_s,
                             f"too long for duration_s = {self.duration_s:g} s: it gives "
                             f"{self.n_steps} step(s) (round(duration_s / dt_s)); a run needs "
                             "at least 2")
        for name in ("eta_d", "eta0"):
            x, y, psi = getattr(self, name)
            if not (abs(x) <= POSITION_LIMIT_M and abs(y) <= POSITION_LIMIT_M
                    and abs(psi) <= HEADING_LIMIT_DEG):
                raise FieldError(name, getattr(self, name),
                                 f"must be [x m, y m, heading deg] with |x|, |y| <= "
                                 f"{POSITION_LIMIT_M:g} m and |heading| <= "
                                 f"{HEADING_LIMIT_DEG:g} deg")
        u, v, r = self.nu0
        if not (abs(u) <= SPEED_LIMIT_MPS and abs(v) <= SPEED_LIMIT_MPS
                and abs(r) <= YAW_RATE_LIMIT_DEG_S):
            raise FieldError("nu0", self.nu0,
                             f"must be [u m/s, v m/s, r deg/s] with |u|, |v| <= "
                             f"{SPEED_LIMIT_MPS:g} m/s and |r| <= {YAW_RATE_LIMIT_DEG_S:g} deg/s")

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

    def __post_init__(self) -> None:
        require(self, ("measurement_period_s", "feedback_period_s", "heartbeat_period_s"),
                lambda x: 0.0 < x <= TIME_LIMIT_S,
                f"must be in (0, {TIME_LIMIT_S:g}] s (longer than any run)")
        require(self, "feedback_deadband_n", lambda x: 0.0 <= x <= FORCE_LIMIT_N,
                f"must be in [0, {FORCE_LIMIT_N:g}] N")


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
        require(self, ("controller_timeout_s", "feedback_timeout_s", "measurement_timeout_s",
                       "thrust_timeout_s"), lambda x: 0.0 < x <= TIME_LIMIT_S,
                f"must be in (0, {TIME_LIMIT_S:g}] s (longer than any run: never fires)")
        require(self, "failsafe_ramp_per_s", lambda x: 0.0 < x <= TIME_LIMIT_S,
                f"must be in (0, {TIME_LIMIT_S:g}] per s")
        require(self, "failsafe_hold_s", lambda x: 0.0 <= x <= TIME_LIMIT_S,
                f"must be in [0, {TIME_LIMIT_S:g}] s")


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
    sensors: SensorParams = field(default_factory=SensorParams)  # DGNSS + gyro (issue 13)
    dp_filter: FilterParams = field(default_factory=FilterParams)  # ahead of eq. (12)
    events: tuple[Event, ...] = ()  # [[events]]: squalls, sea states, moves (model/events.py)

    def __post_init__(self) -> None:
        kinds = [t.kind for t in self.thrusters]
        if len(self.thrusters) != 6 or kinds.count("azimuth") != 1 or kinds[5] != "azimuth":
            raise ValueError(
                "thrusters: need 6 thrusters, No.6 the only azimuth (channels p1..p6, beta6)"
            )
        self._check_step_stability()
        self._check_position_reference()
        check_events(self.events, self.run.duration_s, self.environment.waves, self.run.dt_s)

    def schedule(self) -> EventSchedule:
        """The events over the base set point and environment (dphil.model.events)."""
        env = self.environment
        return EventSchedule(self.events, self.run.eta_d, env.wind, env.waves, env.current)

    def _check_step_stability(self) -> None:
        """run.dt_s must be shorter than the step at which an explicit Euler update of the
        observer (12), the weight law (22) or the lambda-hat law (33) diverges (beyond it the
        run ends in NaN, or lambda-hat silently grows to 1e200 while the pitch saturates)."""
        dt = self.run.dt_s
        limits = [self.observer.euler_step_limit(), self.controller.euler_step_limit()]
        if self.dp_filter.enabled:
            limits.append(self.dp_filter.euler_step_limit())
        for limit, gains in limits:
            if dt >= limit:
                raise FieldError("run.dt_s", dt,
                                 f"must be < {limit:.3g} s: with {gains} the explicit Euler "
                                 "step diverges at or above it; shorten the step or lower the "
                                 "gains")

    def _check_position_reference(self) -> None:
        """With ``[sensors]`` on, a fix comes every 1/position_rate_hz: the controller's
        staleness timeout must outlast that period (else every gap reads as a lost reference).
        With ``[dp_filter]`` on, the filter must converge from fix to fix at that period."""
        if self.sensors.enabled:
            check_fix_rate(self.sensors, self.run.dt_s)  # at most a fix per step
            period = self.sensors.period_s
            timeout = self.watchdog.measurement_timeout_s
            if timeout <= period:
                raise FieldError("watchdog.measurement_timeout_s", timeout,
                                 f"must be > the fix period 1 / sensors.position_rate_hz = "
                                 f"{period:g} s (a fix is stale only when one is missed)")
        if self.dp_filter.enabled:  # the sampled-data filter must converge at the fix rate
            # first the gains: continuous dynamics that decay too slowly are not the rate's fault
            check_error_decay(self.dp_filter, FILTER_TIME_CONSTANT_MAX_S, "dp_filter.k3_per_s3")
            dt = self.run.dt_s
            if self.sensors.enabled:
                key, value, period = ("sensors.position_rate_hz", self.sensors.position_rate_hz,
                                      self.sensors.period_s)
            else:
                key, value = "protocol.measurement_period_s", self.protocol.measurement_period_s
                period = value
            period = max(period, dt)
            radius = sampled_radius(self.dp_filter, period, dt)
            if radius >= math.exp(-period / FILTER_TIME_CONSTANT_MAX_S):
                what = (f"its error grows by {radius:.4g} from one fix to the next"
                        if radius >= 1.0 else f"its error decays with a time constant of "
                        f"{-period / math.log(radius):.0f} s (at most "
                        f"{FILTER_TIME_CONSTANT_MAX_S:g} s)")
                raise FieldError(key, value,
                                 f"too slow for the DP filter: {what}; give fixes more often, "
                                 "or lower dp_filter.cutoff_ratio or "
                                 "dp_filter.injection_smoothing")


def scenario_dir() -> Path:
    """Where the packaged scenarios live (top-level scenarios/, or the installed copy)."""
    here = Path(__file__).resolve().parent
    for cand in (here / "data", here.parent / "scenarios"):
        if (cand / "paper.toml").exists():
            return cand
    return here / "data"


def scenario_path(name_or_path: str, relative_to: Path | None = None) -> Path:
    """Resolve a scenario name (``paper``: always the packaged one, whatever the working
    directory holds) or a path to a file (one with a ``.toml``/``.json`` suffix or a directory
    part; relative paths from ``relative_to``'s directory when given, as ``extends`` does)."""
    p = Path(name_or_path)
    if p.suffix not in (".toml", ".json") and len(p.parts) == 1:  # a bare name
        cand = scenario_dir() / f"{name_or_path}.toml"
        if cand.exists():
            return cand
        if not p.is_file():
            known = sorted(x.stem for x in scenario_dir().glob("*.toml"))
            raise ConfigError(f"unknown scenario {name_or_path!r} (known: {', '.join(known)})")
    if relative_to is not None and not p.is_absolute():
        p = relative_to.parent / p
    if p.is_dir():
        raise ConfigError(f"scenario {name_or_path!r} is a directory, not a scenario file "
                          "(a .toml file, a .json file written by dphil, or a scenario name)")
    if p.exists() and not p.is_file():  # a FIFO, a device: reading it could block
        raise ConfigError(f"scenario {name_or_path!r} is not a regular file (a .toml file, a "
                          ".json file written by dphil, or a scenario name)")
    if not p.is_file():
        raise ConfigError(f"scenario file {p} does not exist")
    return p


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """Tables merge key by key; any other value (arrays included) replaces the base's."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _text(path: Path) -> str:
    """The file's text; a file that cannot be read or is not UTF-8 is a ConfigError."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the scenario file: {exc.strerror}") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ConfigError(f"{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                          f"{exc.start}, line {line}); scenario files must be UTF-8") from None


def _read(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A scenario file as a dict, with ``extends = "paper"`` (or a path) resolved."""
    data: Any
    text = _text(path)
    if path.suffix == ".json":  # a resolved scenario written by save_scenario
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path}: {exc}") from None
        except RecursionError:
            raise ConfigError(f"{path}: nested too deeply for a scenario") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: the top level must be a JSON object (the scenario's "
                              f"tables), got a JSON {_json_kind(data)}")
    else:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: {exc}") from None
        except RecursionError:
            raise ConfigError(f"{path}: nested too deeply for a scenario") from None
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ConfigError(f"{path}: extends: expected a scenario name or file, got {parent!r}")
    base_path = scenario_path(parent, relative_to=path)
    if base_path.resolve() in seen:
        raise ConfigError(f"{path}: extends: {parent!r} extends itself")
    base = _read(base_path, (*seen, path.resolve()))
    base.pop("name", None)  # a child is named after its own file unless it says otherwise
    events = [*_event_list(base, base_path), *_event_list(data, path)]
    merged = _merge(base, data)
    if events:  # a child's [[events]] come after its base's, not instead of them
        merged["events"] = events
    return merged


def _event_list(data: dict[str, Any], path: Path) -> list[Any]:
    """The ``[[events]]`` of a scenario file's data (an array of tables), or []."""
    events = data.get("events", [])
    if not isinstance(events, list):
        raise ConfigError(f"{path}: events: expected an array of tables ([[events]]), got "
                          f"{_json_kind(events)}")
    return events


def _json_kind(value: Any) -> str:
    kinds = {list: "array", str: "string", bool: "boolean", int: "number", float: "number"}
    return "null" if value is None else kinds.get(type(value), type(value).__name__)


def _blamed(exc: ConfigError, root: str, overrides: list[tuple[list[str], str]]) -> ConfigError:
    """``exc``, saying which ``--set`` gave the value if one set the key its message names."""
    msg = str(exc)
    for keys, text in reversed(overrides):
        key = f"{root} {'.'.join(keys)}"
        if msg.startswith(key) and msg[len(key):len(key) + 1] in ("", " ", ".", "[", ":"):
            return ConfigError(f"{msg} (from --set {text})")
    return exc


def load_scenario(name_or_path: str = "paper", overrides: list[str] | None = None) -> Scenario:
    """Load a scenario file, apply ``KEY=VALUE`` overrides, validate into a :class:`Scenario`.

    A file may start from another with ``extends = "paper"``: its tables are merged into the
    base's key by key, other values (arrays of thrusters included) replace the base's, and its
    ``[[events]]`` follow the base's (``--set events=[...]`` replaces them all).
    """
    path = scenario_path(name_or_path)
    data = _read(path, (path.resolve(),))
    applied = []
    for text in overrides or []:
        keys, value = parse_override(text)
        apply_override(data, keys, value)
        applied.append((keys, text))
    data.setdefault("name", path.stem)
    root = f"{path}:"  # messages read "FILE: run.dt_s = ..."
    events = data.pop("events", None)  # one table per event, of several kinds: parsed apart
    try:
        sc = from_mapping(Scenario, data, root)
        if events is None:
            return sc
        return replace(sc, events=parse_events(events, root, sc.run.duration_s,
                                               sc.environment.waves, sc.run.dt_s))
    except ConfigError as exc:
        raise _blamed(exc, root, applied) from None


def save_scenario(sc: Scenario, path: Path) -> Path:
    """Write the fully resolved scenario as JSON (loadable by :func:`load_scenario`): what the
    node processes of one run read, so that all of them run exactly the same parameters."""
    path.write_text(json.dumps(to_dict(sc), indent=1) + "\n")
    return path

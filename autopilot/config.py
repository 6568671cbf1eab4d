"""Parameter files: loaded once, validated, typed.

Every fact about the vehicle, the controller and the plant lives in a YAML file
under ``params/`` (installed as the package ``octo_params``).  This module turns
those files into frozen dataclasses and refuses anything it cannot trust with a
:class:`ConfigError` that names the file, the key and the reason in one line.
Command-line tools catch it, print that line and exit with code 2.

Nothing here is flight-control math; the derived matrices (``B_Om`` and so on)
are computed in :mod:`autopilot.control.effectiveness` from these values.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

#: Lowest loop rate anything here may run at.
MIN_RATE_HZ = 50.0

EXIT_CONFIG_ERROR = 2


class ConfigError(Exception):
    """A parameter or scenario file that cannot be used.

    ``str(err)`` is the one line shown to the user: ``FILE: KEY: REASON``.
    """

    def __init__(self, file: str | Path, key: str, reason: str):
        self.file = str(file)
        self.key = key
        self.reason = reason
        where = f"{self.file}: {key}" if key else self.file
        super().__init__(" ".join(f"{where}: {reason}".splitlines()))


def params_dir() -> Path:
    """The directory holding the shipped parameter files."""
    return Path(str(resources.files("octo_params")))


class _Loader(yaml.SafeLoader):
    """YAML 1.1 reads ``1e-3`` (no dot) as a string; parameter files mean a number."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def read_yaml(path: str | Path) -> dict:
    """Read a YAML mapping, turning every failure into a :class:`ConfigError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(path, "", "file not found") from None
    except OSError as exc:
        raise ConfigError(path, "", f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(path, "", "not UTF-8 text") from None
    try:
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f"line {mark.line + 1}" if mark is not None else "parse"
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(path, line, f"invalid YAML: {problem}") from None
    except (ValueError, TypeError, OverflowError, RecursionError) as exc:
        raise ConfigError(path, "parse", f"invalid YAML: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(path, "", "expected a mapping at the top level, "
                          f"got {type(data).__name__}")
    return data


class Section:
    """A YAML mapping being read: tracks the file and the dotted key path for errors,
    and refuses keys nobody asked for (a misspelt key must not be silently ignored)."""

    def __init__(self, data: Mapping, file: str | Path, prefix: str = ""):
        if not isinstance(data, Mapping):
            raise ConfigError(file, prefix or "(top)",
                              f"expected a mapping, got {type(data).__name__}")
        self.data = data
        self.file = file
        self.prefix = prefix
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def fail(self, name: str, reason: str) -> ConfigError:
        return ConfigError(self.file, self.key(name), reason)

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = ...) -> Any:
        self.used.add(name)
        if name not in self.data:
            if default is ...:
                raise self.fail(name, "missing")
            return default
        return self.data[name]

    def section(self, name: str, required: bool = True) -> Section:
        value = self.raw(name, ... if required else {})
        if value is None:
            value = {}
        return Section(value, self.file, self.key(name))

    def number(self, name: str, default: Any = ..., *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False, hi_open: bool = False) -> float:
        value = self.raw(name, default)
        return self._check_number(name, value, lo, hi, lo_open, hi_open)

    def _check_number(self, name, value, lo, hi, lo_open, hi_open) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(name, f"expected a number, got {_describe(value)}")
        try:
            value = float(value)
        except OverflowError:
            raise self.fail(name, "must be finite, got an integer too large") from None
        if not math.isfinite(value):
            raise self.fail(name, f"must be finite, got {value}")
        if lo is not None and (value <= lo if lo_open else value < lo):
            raise self.fail(name, f"must be {'>' if lo_open else '>='} {lo:g}, got {value:g}")
        if hi is not None and (value >= hi if hi_open else value > hi):
            raise self.fail(name, f"must be {'<' if hi_open else '<='} {hi:g}, got {value:g}")
        return value

    def integer(self, name: str, default: Any = ..., *, lo: int | None = None,
                hi: int | None = None) -> int:
        value = self.raw(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, f"expected an integer, got {_describe(value)}")
        if lo is not None and value < lo:
            raise self.fail(name, f"must be >= {lo}, got {value}")
        if hi is not None and value > hi:
            raise self.fail(name, f"must be <= {hi}, got {value}")
        return value

    def boolean(self, name: str, default: Any = ...) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.fail(name, f"expected true or false, got {_describe(value)}")
        return value

    def string(self, name: str, default: Any = ..., *,
               choices: tuple[str, ...] | None = None) -> str:
        value = self.raw(name, default)
        if not isinstance(value, str):
            raise self.fail(name, f"expected a string, got {_describe(value)}")
        if choices is not None and value not in choices:
            raise self.fail(name, f"must be one of {', '.join(choices)}, got {value!r}")
        return value

    def vector(self, name: str, length: int, default: Any = ..., *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False, hi_open: bool = False) -> tuple:
        value = self.raw(name, default)
        if not isinstance(value, (list, tuple)):
            raise self.fail(name, f"expected a list of {length} numbers, got {_describe(value)}")
        if len(value) != length:
            raise self.fail(name, f"expected {length} numbers, got {len(value)}")
        out = []
        for i, item in enumerate(value):
            out.append(self._check_number(f"{name}[{i}]", item, lo, hi, lo_open, hi_open))
        return tuple(out)

    def finish(self) -> None:
        """Refuse keys that were not read."""
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            raise self.fail(str(unknown[0]), "unknown key")


def _describe(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, bool):
        return f"the boolean {value}"
    return type(value).__name__


# --------------------------------------------------------------------- vehicle

@dataclass(frozen=True)
class BatteryParams:
    """The flight battery's physical facts (``battery`` in ``vehicle.yaml``).

    The open-circuit voltage of a cell is linear in its charge between
    ``cell_empty_v`` (no charge left) and ``cell_full_v`` (full); the terminal voltage
    is that minus current times ``cells * cell_internal_resistance_ohm``.  How fast the
    simulated pack drains is runtime tuning (``SIM_BAT_DRAIN``, ``SIM_BAT_MIN_PCT`` in
    ``mavlink_parameters.yaml``), see :mod:`autopilot.battery`."""

    cells: int                           # in series
    capacity_mah: float
    cell_full_v: float                   # open-circuit voltage of a full cell
    cell_empty_v: float                  # open-circuit voltage of an empty cell
    cell_internal_resistance_ohm: float  # per cell (PX4's BAT_R_INTERNAL is per cell too)

    @property
    def internal_resistance_ohm(self) -> float:
        """Of the whole pack (cells in series)."""
        return self.cells * self.cell_internal_resistance_ohm


#: BATTERY_STATUS carries 10 + 4 (``voltages_ext``) cell voltages.
MAX_BATTERY_CELLS = 14


def parse_battery(sec: Section) -> BatteryParams:
    battery = BatteryParams(
        cells=sec.integer("cells", lo=1, hi=MAX_BATTERY_CELLS),
        capacity_mah=sec.number("capacity_mah", lo=0.0, lo_open=True, hi=1e6),
        cell_full_v=sec.number("cell_full_v", lo=0.0, lo_open=True, hi=5.0),
        cell_empty_v=sec.number("cell_empty_v", lo=0.0, lo_open=True, hi=5.0),
        cell_internal_resistance_ohm=sec.number("cell_internal_resistance_ohm", lo=0.0, hi=1.0),
    )
    sec.finish()
    if battery.cell_empty_v >= battery.cell_full_v:
        raise sec.fail("cell_empty_v", f"must be below cell_full_v ({battery.cell_full_v:g}), "
                       f"got {battery.cell_empty_v:g}")
    return battery


@dataclass(frozen=True, eq=False)
class VehicleParams:
    """Physical octorotor (SPEC §2-3) and its battery."""

    mass: float
    Ixx: float
    Iyy: float
    Izz: float
    b: float                 # thrust factor, N s^2
    d: float                 # drag factor, N m s^2
    Jr: float                # rotor inertia, kg m^2
    L: float                 # arm length, m
    arm_angle_deg: float     # l = L cos(arm_angle)
    g: float
    omega_min: float         # rad/s
    omega_max: float         # rad/s
    motor_time_constant_s: float
    roll_signs: tuple
    pitch_signs: tuple
    yaw_signs: tuple
    battery: BatteryParams

    @property
    def l(self) -> float:
        """Moment arm ``l = L cos(pi/8)`` for the star octorotor (paper §2.1)."""
        return self.L * math.cos(math.radians(self.arm_angle_deg))

    @property
    def spin_signs(self) -> tuple:
        """Signs of eq. 4, ``Omega_r = sum_i sign_i Omega_i``: the yaw-row pattern."""
        return self.yaw_signs

    def scaled(self, mass_scale: float = 1.0, inertia_scale: float = 1.0) -> VehicleParams:
        return dataclasses.replace(
            self, mass=self.mass * mass_scale, Ixx=self.Ixx * inertia_scale,
            Iyy=self.Iyy * inertia_scale, Izz=self.Izz * inertia_scale)

    def with_overrides(self, **changes) -> VehicleParams:
        return dataclasses.replace(self, **changes)


def _rotor_signs(sec: Section, name: str) -> tuple:
    values = sec.vector(name, 8)
    for i, v in enumerate(values):
        if v not in (-1.0, 0.0, 1.0):
            raise sec.fail(f"{name}[{i}]", f"must be -1, 0 or 1, got {v:g}")
    return tuple(int(v) for v in values)


def parse_vehicle(data: Mapping, file: str | Path) -> VehicleParams:
    sec = Section(data, file)
    inertia = sec.section("inertia_kg_m2")
    rotor_map = sec.section("rotor_map")
    battery = sec.section("battery")
    vehicle = VehicleParams(
        mass=sec.number("mass_kg", lo=0.0, lo_open=True),
        Ixx=inertia.number("Ixx", lo=0.0, lo_open=True),
        Iyy=inertia.number("Iyy", lo=0.0, lo_open=True),
        Izz=inertia.number("Izz", lo=0.0, lo_open=True),
        b=sec.number("thrust_factor_b", lo=0.0, lo_open=True),
        d=sec.number("drag_factor_d", lo=0.0, lo_open=True),
        Jr=sec.number("rotor_inertia_Jr", lo=0.0),
        L=sec.number("arm_length_L_m", lo=0.0, lo_open=True),
        arm_angle_deg=sec.number("arm_angle_deg", lo=0.0, hi=90.0, hi_open=True),
        g=sec.number("gravity_m_s2", lo=0.0, lo_open=True),
        omega_min=sec.number("rotor_speed_min_rad_s", lo=0.0),
        omega_max=sec.number("rotor_speed_max_rad_s", lo=0.0, lo_open=True),
        motor_time_constant_s=sec.number("motor_time_constant_s", 0.0, lo=0.0, hi=1.0),
        roll_signs=_rotor_signs(rotor_map, "roll"),
        pitch_signs=_rotor_signs(rotor_map, "pitch"),
        yaw_signs=_rotor_signs(rotor_map, "yaw"),
        battery=parse_battery(battery),
    )
    inertia.finish()
    rotor_map.finish()
    sec.finish()
    if vehicle.omega_min >= vehicle.omega_max:
        raise ConfigError(file, "rotor_speed_min_rad_s", "must be below rotor_speed_max_rad_s")
    signs = np.array([[1.0] * 8, vehicle.roll_signs, vehicle.pitch_signs, vehicle.yaw_signs])
    if np.linalg.matrix_rank(signs) < 4:
        raise ConfigError(file, "rotor_map",
                          "singular rotor map: thrust, roll, pitch and yaw rows "
                          "are not independent")
    hover_u = vehicle.mass * vehicle.g / (8.0 * vehicle.b)
    if math.sqrt(hover_u) >= vehicle.omega_max:
        raise ConfigError(file, "rotor_speed_max_rad_s",
                          f"cannot hover: hover speed {math.sqrt(hover_u):.1f} rad/s exceeds it")
    return vehicle


# ------------------------------------------------------------------ controller

@dataclass(frozen=True)
class SlidingModeParams:
    Q_diag: tuple
    Phi_a_diag: tuple
    rho: float
    delta: float
    Gamma_diag: tuple
    switching: str           # "implicit" or "explicit" sampling of the switching term


@dataclass(frozen=True)
class PositionParams:
    kp: tuple
    kd: tuple
    output_unit: str         # "deg" or "accel"
    tilt_limit_deg: float


@dataclass(frozen=True)
class AllocationParams:
    min_relative_eigenvalue: float
    replan_tolerance: float


@dataclass(frozen=True)
class FdiParams:
    min_expected_speed: float
    speed_noise_std: float
    cusum_drift: float
    cusum_threshold: float
    smoothing_time_s: float
    degraded_below: float
    failed_below: float
    max_command_delay_s: float = 0.0
    probe_speed_rad_s: float = 0.0


@dataclass(frozen=True)
class LimitParams:
    lost_tilt_deg: float
    lost_altitude_error_m: float


@dataclass(frozen=True)
class ControllerParams:
    rate_hz: float
    sliding_mode: SlidingModeParams
    position: PositionParams
    allocation: AllocationParams
    fdi: FdiParams
    limits: LimitParams

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


def parse_controller(data: Mapping, file: str | Path) -> ControllerParams:
    sec = Section(data, file)
    rate = sec.number("rate_hz", lo=MIN_RATE_HZ)
    sm = sec.section("sliding_mode")
    sliding = SlidingModeParams(
        Q_diag=sm.vector("Q_diag", 12, lo=0.0, lo_open=True),
        Phi_a_diag=sm.vector("Phi_a_diag", 4, hi=0.0, hi_open=True),
        rho=sm.number("rho", lo=0.0),
        delta=sm.number("delta", lo=0.0, lo_open=True),
        Gamma_diag=sm.vector("Gamma_diag", 4, hi=0.0, hi_open=True),
        switching=sm.string("switching", "implicit", choices=("implicit", "explicit")),
    )
    sm.finish()
    ps = sec.section("position")
    position = PositionParams(
        kp=ps.vector("kp", 2, lo=0.0),
        kd=ps.vector("kd", 2, lo=0.0),
        output_unit=ps.string("output_unit", choices=("deg", "accel")),
        tilt_limit_deg=ps.number("tilt_limit_deg", lo=0.0, lo_open=True, hi=80.0),
    )
    ps.finish()
    al = sec.section("allocation")
    allocation = AllocationParams(
        min_relative_eigenvalue=al.number("min_relative_eigenvalue", lo=0.0, lo_open=True, hi=1.0),
        replan_tolerance=al.number("replan_tolerance", 0.0, lo=0.0, hi=0.05),
    )
    al.finish()
    fd = sec.section("fdi")
    fdi = FdiParams(
        min_expected_speed=fd.number("min_expected_speed_rad_s", lo=0.0, lo_open=True),
        speed_noise_std=fd.number("speed_noise_std_rad_s", lo=0.0, lo_open=True),
        cusum_drift=fd.number("cusum_drift", lo=0.0),
        cusum_threshold=fd.number("cusum_threshold", lo=0.0, lo_open=True),
        smoothing_time_s=fd.number("smoothing_time_s", lo=0.0),
        degraded_below=fd.number("degraded_below", lo=0.0, hi=1.0),
        failed_below=fd.number("failed_below", lo=0.0, hi=1.0),
        max_command_delay_s=fd.number("max_command_delay_s", lo=0.0, hi=0.5),
        probe_speed_rad_s=fd.number("probe_speed_rad_s", lo=0.0),
    )
    fd.finish()
    if fdi.failed_below >= fdi.degraded_below:
        raise ConfigError(file, "fdi.failed_below", "must be below fdi.degraded_below")
    if fdi.probe_speed_rad_s < fdi.min_expected_speed:
        raise ConfigError(file, "fdi.probe_speed_rad_s",
                          "must be at least fdi.min_expected_speed_rad_s (else the FDI "
                          "cannot judge a probed rotor)")
    lm = sec.section("limits")
    limits = LimitParams(
        lost_tilt_deg=lm.number("lost_tilt_deg", lo=0.0, lo_open=True, hi=180.0),
        lost_altitude_error_m=lm.number("lost_altitude_error_m", lo=0.0, lo_open=True),
    )
    lm.finish()
    sec.finish()
    return ControllerParams(rate, sliding, position, allocation, fdi, limits)


# ----------------------------------------------------------------------- plant

@dataclass(frozen=True)
class GustParams:
    enabled: bool
    power: float
    sample_time_s: float


@dataclass(frozen=True)
class PlantParams:
    """Simulator options (SPEC §4): what the plant does beyond the vehicle."""

    rate_hz: float
    seed: int
    ground: bool
    rotor_speed_noise_std: float
    gusts: GustParams
    mass_scale: float
    inertia_scale: float


def parse_plant(data: Mapping, file: str | Path, base: PlantParams | None = None,
                prefix: str = "") -> PlantParams:
    """Parse plant options.  With ``base`` every key is optional (a profile's overrides).

    ``prefix`` is the key path of the options inside ``file`` (``plant`` in a profile)."""
    sec = Section(data, file, prefix)

    def d(value):
        return ... if base is None else value

    gs = sec.section("gusts", required=base is None)
    bg = base.gusts if base else None
    gusts = GustParams(
        enabled=gs.boolean("enabled", d(bg and bg.enabled)),
        power=gs.number("power", d(bg and bg.power), lo=0.0),
        sample_time_s=gs.number("sample_time_s", d(bg and bg.sample_time_s), lo=0.0, lo_open=True),
    )
    gs.finish()
    me = sec.section("model_error", required=base is None)
    plant = PlantParams(
        rate_hz=sec.number("rate_hz", d(base and base.rate_hz), lo=MIN_RATE_HZ),
        seed=sec.integer("seed", d(base and base.seed), lo=0),
        ground=sec.boolean("ground", d(base and base.ground)),
        rotor_speed_noise_std=sec.number("rotor_speed_noise_std_rad_s",
                                         d(base and base.rotor_speed_noise_std), lo=0.0),
        gusts=gusts,
        mass_scale=me.number("mass_scale", d(base and base.mass_scale), lo=0.0, lo_open=True),
        inertia_scale=me.number("inertia_scale", d(base and base.inertia_scale),
                                lo=0.0, lo_open=True),
    )
    me.finish()
    sec.finish()
    return plant


# --------------------------------------------------------------------- profile

@dataclass(frozen=True)
class Profile:
    """A named plant profile: vehicle facts both sides know, plus simulator options."""

    name: str
    description: str
    vehicle_overrides: dict
    plant: PlantParams


_VEHICLE_OVERRIDABLE = {"motor_time_constant_s": "motor_time_constant_s"}


def parse_profile(data: Mapping, file: str | Path, name: str, base_plant: PlantParams) -> Profile:
    sec = Section(data, file)
    description = sec.string("description", "")
    vs = sec.section("vehicle", required=False)
    overrides = {}
    for key, attr in _VEHICLE_OVERRIDABLE.items():
        if vs.has(key):
            overrides[attr] = vs.number(key, lo=0.0, hi=1.0)
    vs.finish()
    plant_data = sec.raw("plant", {})
    plant = parse_plant({} if plant_data is None else plant_data, file, base=base_plant,
                        prefix="plant")
    sec.finish()
    return Profile(name, description, overrides, plant)


# ------------------------------------------------------------------ the bundle

@dataclass(frozen=True, eq=False)
class Params:
    """Everything a flight needs, after a profile is applied.

    ``vehicle`` is what the controller is designed for; ``plant_vehicle`` is what
    the simulator flies (they differ only under a profile's ``model_error``).
    """

    vehicle: VehicleParams
    controller: ControllerParams
    plant: PlantParams
    profile: Profile
    source: Path = field(default_factory=Path)

    @property
    def plant_vehicle(self) -> VehicleParams:
        return self.vehicle.scaled(self.plant.mass_scale, self.plant.inertia_scale)


def profile_names(directory: Path | None = None) -> list[str]:
    directory = Path(directory) if directory else params_dir()
    return sorted(p.stem for p in (directory / "profiles").glob("*.yaml"))


def resolve_profile_path(profile: str, directory: Path) -> Path:
    candidate = Path(profile)
    if candidate.suffix in (".yaml", ".yml") and candidate.exists():
        return candidate
    path = directory / "profiles" / f"{profile}.yaml"
    if not path.exists():
        names = ", ".join(profile_names(directory)) or "none"
        raise ConfigError(path, "", f"no such profile {profile!r} (shipped: {names})")
    return path


def load_params(directory: str | Path | None = None, profile: str = "paper",
                vehicle_file: str | Path | None = None,
                controller_file: str | Path | None = None) -> Params:
    """Load ``vehicle.yaml``, ``controller.yaml``, ``plant.yaml`` and a profile.

    ``directory`` defaults to the shipped parameters; single files can be swapped.
    """
    directory = Path(directory) if directory else params_dir()
    vpath = Path(vehicle_file) if vehicle_file else directory / "vehicle.yaml"
    cpath = Path(controller_file) if controller_file else directory / "controller.yaml"
    ppath = directory / "plant.yaml"
    vehicle = parse_vehicle(read_yaml(vpath), vpath)
    controller = parse_controller(read_yaml(cpath), cpath)
    plant = parse_plant(read_yaml(ppath), ppath)
    prof_path = resolve_profile_path(profile, directory)
    prof = parse_profile(read_yaml(prof_path), prof_path, Path(profile).stem, plant)
    vehicle = vehicle.with_overrides(**prof.vehicle_overrides)
    if prof.plant.rate_hz < controller.rate_hz:
        in_profile = "rate_hz" in (read_yaml(prof_path).get("plant") or {})
        raise ConfigError(prof_path if in_profile else ppath,
                          "plant.rate_hz" if in_profile else "rate_hz",
                          f"plant rate {prof.plant.rate_hz:g} Hz is below the controller's "
                          f"{controller.rate_hz:g} Hz")
    return Params(vehicle, controller, prof.plant, prof, directory)


# ------------------------------------------------------------------------ SITL

@dataclass(frozen=True)
class Endpoint:
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.host}:{self.port}"


@dataclass(frozen=True)
class GcsLinkParams:
    name: str
    local_port: int
    remote: Endpoint


@dataclass(frozen=True)
class SitlParams:
    """The two-process SITL: identities, links, home and timeouts (params/sitl.yaml)."""

    system_id: int
    component_id: int
    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float
    sim: Endpoint
    sim_system_id: int
    sim_component_id: int
    state_rate_hz: float
    motor_timeout_s: float
    link_timeout_s: float
    lockstep_resend_s: float
    lockstep_spin_s: float
    gcs_links: tuple
    heartbeat_hz: float
    stream_hz: dict              # MAVLink message name -> default rate on the GCS links
    stats_hz: float
    spin_s: float


def _port(sec: Section, name: str, default: Any = ...) -> int:
    return sec.integer(name, default, lo=1, hi=65535)


def _host(sec: Section, name: str, default: Any = ...) -> str:
    import ipaddress
    value = sec.string(name, default)
    if value != "localhost":
        try:
            ipaddress.ip_address(value)
        except ValueError:
            raise sec.fail(name, f"expected an IP address, got {value!r}") from None
    return value


def _stream_rates(sec: Section) -> dict:
    """``{MESSAGE_NAME: rate_hz}``; which names are streamed is the flight controller's
    business (it refuses the ones it cannot build)."""
    rates = {}
    for name in sec.data:
        if not (isinstance(name, str) and name.isupper()):
            raise sec.fail(str(name), "expected a MAVLink message name in capitals")
        rates[name] = sec.number(name, lo=0.0, hi=400.0)
    sec.finish()
    return rates


def parse_sitl(data: Mapping, file: str | Path) -> SitlParams:
    sec = Section(data, file)
    veh = sec.section("vehicle")
    home = sec.section("home")
    sim = sec.section("sim_link")
    tel = sec.section("telemetry_hz")
    rt = sec.section("realtime")
    links_raw = sec.raw("gcs_links")
    if not isinstance(links_raw, list):
        raise sec.fail("gcs_links", "expected a list of links")
    links = []
    for i, item in enumerate(links_raw):
        ls = Section(item, file, f"gcs_links[{i}]")
        links.append(GcsLinkParams(ls.string("name"), _port(ls, "local_port"),
                                   Endpoint(_host(ls, "remote_host"), _port(ls, "remote_port"))))
        ls.finish()
    if len({link.local_port for link in links}) != len(links):
        raise sec.fail("gcs_links", "two links share a local port")
    sitl = SitlParams(
        system_id=veh.integer("system_id", lo=1, hi=255),
        component_id=veh.integer("component_id", lo=1, hi=255),
        home_lat_deg=home.number("lat_deg", lo=-90.0, hi=90.0),
        home_lon_deg=home.number("lon_deg", lo=-180.0, hi=180.0),
        home_alt_m=home.number("alt_m", lo=-1000.0, hi=10000.0),
        sim=Endpoint(_host(sim, "address"), _port(sim, "port")),
        sim_system_id=sim.integer("system_id", lo=1, hi=255),
        sim_component_id=sim.integer("component_id", lo=1, hi=255),
        state_rate_hz=sim.number("state_rate_hz", lo=MIN_RATE_HZ),
        motor_timeout_s=sim.number("motor_timeout_s", lo=0.0, lo_open=True, hi=10.0),
        link_timeout_s=sim.number("link_timeout_s", lo=0.0, lo_open=True, hi=60.0),
        lockstep_resend_s=sim.number("lockstep_resend_s", lo=0.0, lo_open=True, hi=10.0),
        lockstep_spin_s=sim.number("lockstep_spin_s", 0.0, lo=0.0, hi=0.1),
        gcs_links=tuple(links),
        heartbeat_hz=tel.number("heartbeat", lo=0.1, hi=50.0),
        stream_hz=_stream_rates(tel.section("streams")),
        stats_hz=tel.number("stats", lo=0.0, hi=50.0),
        spin_s=rt.number("spin_s", lo=0.0, hi=0.01),
    )
    for s in (veh, home, sim, tel, rt):
        s.finish()
    sec.finish()
    if (sitl.sim_system_id, sitl.sim_component_id) == (sitl.system_id, sitl.component_id):
        raise ConfigError(file, "sim_link.component_id",
                          "the simulator must not share the vehicle's system and component id")
    return sitl


def load_sitl(directory: str | Path | None = None, file: str | Path | None = None) -> SitlParams:
    path = Path(file) if file else (Path(directory) if directory else params_dir()) / "sitl.yaml"
    return parse_sitl(read_yaml(path), path)

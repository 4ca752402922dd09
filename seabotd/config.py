"""Configuration: TOML files validated once, at start, into frozen pydantic models.

Every model refuses unknown keys, wrong types (strictly: only an integer converts, to a
float), infinities and NaN, and values beyond sane bounds (docs/configuration.md); a
file over 1 MiB is refused unread. The defaults describe the reference SeaBot float
(paper Tables 1 and 3, docs/hardware.md); ``config/default.toml`` spells them out and a test
keeps the two equal. Conventions: SI units in every key, z positive downward, piston
volume V_p relative to neutral buoyancy at the surface, positive = more buoyant.
"""

from __future__ import annotations

import functools
import math
import tomllib
import types
import typing
from collections.abc import Collection
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from seabotd.errors import ConfigError
from seabotd.files import read_capped

CONFIG_VERSION = 1
MAX_CHI_M2 = 1e-4
"""The largest plausible compressibility: 5 L lost at 50 m (the reference float: 2e-6)."""

MAX_FILE_BYTES = 1024 * 1024
"""A config or mission file larger than this (1 MiB) is refused unread."""
Backend = Literal["sim", "hardware"]
"""Under `--sim`, a device's backend: its emulator (default), or the real device on its
bus or port (a bench with one real device and the simulated float). Without `--sim`
every device is the real one."""


@functools.cache
def _tuple_fields(model: type[BaseModel]) -> frozenset[str]:
    """Names of the fields of `model` annotated as a tuple (or an optional one)."""
    names = set()
    for name, info in model.model_fields.items():
        annotation = info.annotation
        options = (
            typing.get_args(annotation)
            if typing.get_origin(annotation) in (typing.Union, types.UnionType)
            else (annotation,)
        )
        if any(typing.get_origin(a) is tuple for a in options):
            names.add(name)
    return frozenset(names)


class Section(BaseModel):
    """Base of every configuration section: frozen, unknown keys refused, strict types.

    Strict: a wrong type is refused, never converted (``depth_m = true`` is not 1 m,
    ``mass_kg = "9"`` is not 9 kg); an integer is still a valid float, a table a valid
    sub-section and, below, an array a valid tuple. Infinities and NaN are refused.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _arrays_are_tuples(cls, data: Any) -> Any:
        # TOML (and JSON) have arrays, not tuples; strict mode takes only a tuple.
        if isinstance(data, dict):
            fields = _tuple_fields(cls)
            if any(isinstance(data.get(name), list) for name in fields):
                data = {
                    k: tuple(v) if k in fields and isinstance(v, list) else v
                    for k, v in data.items()
                }
        return data


class FloatConfig(Section):
    """Physical parameters of the float as the daemon believes them (paper Tables 1, 3)."""

    mass_kg: float = Field(9.0, gt=0, le=1000)
    added_mass_kg: float = Field(9.0, ge=0, le=1000)
    water_density_kg_m3: float = Field(1025.0, ge=900, le=1300)
    gravity_m_s2: float = Field(9.81, ge=9.7, le=9.9)
    cross_section_m2: float = Field(4.5e-2, ge=1e-4, le=10)
    drag_coefficient: float = Field(1.0, ge=0.01, le=10)
    chi_m2: float = Field(2.15e-6, ge=-1e-3, le=1e-3)
    piston_volume_min_m3: float = Field(-2.148e-5, ge=-0.1, le=0.1)
    piston_volume_max_m3: float = Field(1.503e-4, ge=-0.1, le=0.1)
    piston_rate_max_m3_s: float = Field(1.431e-6, gt=0, le=1e-3)
    piston_rate_mechanical_max_m3_s: float = Field(5.32e-6, gt=0, le=1e-3)
    piston_tick_volume_m3: float = Field(7.16e-8, gt=0, le=1e-3)
    piston_stroke_ticks: int = Field(2400, gt=0, le=10_000_000)
    motor_power_w: float = Field(19.8, ge=0, le=10_000)
    electronics_power_w: float = Field(2.5, ge=0, le=10_000)
    battery_capacity_wh: float = Field(226.0, gt=0, le=1e6)
    max_depth_m: float = Field(50.0, gt=0, le=11_000)

    @model_validator(mode="after")
    def _piston_range(self) -> FloatConfig:
        if self.piston_volume_min_m3 >= self.piston_volume_max_m3:
            raise ValueError("piston_volume_min_m3 must be below piston_volume_max_m3")
        return self

    @property
    def virtual_mass_kg(self) -> float:
        return self.mass_kg + self.added_mass_kg

    @property
    def a(self) -> float:
        """A = rho g / m_v (paper eq. 7)."""
        return self.water_density_kg_m3 * self.gravity_m_s2 / self.virtual_mass_kg

    @property
    def b(self) -> float:
        """B = C_d S rho / (2 m_v) (paper eq. 7)."""
        return (
            self.drag_coefficient
            * self.cross_section_m2
            * self.water_density_kg_m3
            / (2.0 * self.virtual_mass_kg)
        )


class MaterialConfig(Section):
    """Mechanical properties of a hull material (paper Table 2)."""

    young_modulus_pa: float = Field(ge=1e6, le=1e12)
    elastic_limit_pa: float = Field(ge=1e5, le=1e10)
    poisson_ratio: float = Field(gt=-1, lt=0.5)
    density_kg_m3: float = Field(ge=100, le=25_000)


def _pc() -> MaterialConfig:
    return MaterialConfig(
        young_modulus_pa=2.3e9, elastic_limit_pa=65e6, poisson_ratio=0.37, density_kg_m3=1200
    )


def _pom() -> MaterialConfig:
    return MaterialConfig(
        young_modulus_pa=2.8e9, elastic_limit_pa=67e6, poisson_ratio=0.35, density_kg_m3=1410
    )


class HullConfig(Section):
    """Hull geometry and materials (paper section 3.1): a tube closed by two caps."""

    tube: MaterialConfig = Field(default_factory=_pc)
    caps: MaterialConfig = Field(default_factory=_pom)
    tube_outer_diameter_m: float = Field(0.12, gt=0, le=10)
    tube_thickness_m: float = Field(5e-3, ge=1e-4, le=1)
    tube_length_m: float = Field(0.6, gt=0, le=100)
    cap_thickness_m: float = Field(0.02, ge=1e-4, le=1)
    cap_radius_m: float | None = Field(None, gt=0, le=10)  # None: the tube's outer radius
    internal_pressure_pa: float = Field(0.6e5, ge=0, le=1e6)
    float_volume_m3: float = Field(8.8e-3, gt=0, le=10)
    water_compressibility_pa_inv: float = Field(4.27e-10, ge=0, le=1e-8)

    @field_validator("tube", "caps", mode="before")
    @classmethod
    def _material_defaults(cls, value: object, info: ValidationInfo) -> object:
        # A partial [hull.tube] or [hull.caps] keeps the default material's other keys.
        if isinstance(value, dict):
            default = _pc() if info.field_name == "tube" else _pom()
            return {**default.model_dump(), **value}
        return value

    @model_validator(mode="after")
    def _wall(self) -> HullConfig:
        if 2 * self.tube_thickness_m >= self.tube_outer_diameter_m:
            raise ValueError("tube_thickness_m must be less than half the outer diameter")
        return self


class DesignConfig(Section):
    """Inputs of the section 6 validation rules that are not float properties."""

    velocity_disturbance_m_s: float = Field(5e-3, ge=0, le=1)
    velocity_tolerance_m_s: float = Field(0.01, gt=0, le=1)
    energy_delta_z_m: float = Field(50.0, gt=0, le=11_000)
    energy_velocity_m_s: float = Field(0.05, gt=0, le=1)
    target_depth_m: float = Field(0.0, ge=0, le=11_000)


class I2cConfig(Section):
    """The Pi's I2C bus (i2c-dev) that the I2C devices share."""

    device: str = Field("/dev/i2c-1", min_length=1, max_length=255)

    @property
    def name(self) -> str:
        """How probe and log lines name the bus (`i2c-1`)."""
        return self.device.rsplit("/", 1)[-1]


MS5837_FULL_SCALE_BAR = 30.0
"""The MS5837-30BA's range: its `full_scale_bar` is fixed (the 89BSD's is configured)."""


class PressureSensorConfig(Section):
    """External pressure sensor: the TE 89BSD (0-6 bar) or the MS5837-30BA (0-30 bar)."""

    model: Literal["89bsd", "ms5837"] = "89bsd"
    backend: Backend = "sim"
    address: int = Field(0x77, ge=0x03, le=0x77)
    period_s: float = Field(0.2, ge=0.01, le=10)
    reset_wait_s: float = Field(0.03, ge=0, le=1)
    conversion_wait_s: float = Field(0.02, ge=0, le=1)
    timeout_s: float = Field(0.5, ge=0.001, le=60)
    full_scale_bar: float = Field(6.0, ge=1, le=100)
    stuck_samples: int = Field(10, ge=2, le=1000)
    temperature_every: int = Field(5, ge=1, le=1000)
    min_pressure_pa: float = Field(85_000.0, ge=10_000, le=110_000)
    max_rate_pa_s: float = Field(5_000.0, gt=0, le=1e6)
    jump_noise_pa: float = Field(300.0, ge=0, le=1e5)
    confirm_samples: int = Field(5, ge=2, le=100)
    confirm_gap_s: float = Field(1.0, gt=0, le=60)

    @property
    def full_scale_pa(self) -> float:
        """The configured sensor's full scale (the MS5837-30BA's is fixed: 30 bar)."""
        bar = MS5837_FULL_SCALE_BAR if self.model == "ms5837" else self.full_scale_bar
        return bar * 1e5


class PistonConfig(Section):
    """Piston board (docs/hardware.md): set point refresh keeps its 60 s firmware watchdog fed."""

    backend: Backend = "sim"
    address: int = Field(0x38, ge=0x03, le=0x77)
    period_s: float = Field(0.2, ge=0.01, le=10)
    refresh_s: float = Field(5.0, ge=0.05, le=3600)
    timeout_s: float = Field(0.5, ge=0.001, le=60)
    reset_timeout_s: float = Field(300.0, gt=0, le=3600)
    firmware_watchdog_s: float = Field(60.0, gt=0, le=3600)
    jam_timeout_s: float = Field(3.0, gt=0, le=600)
    command_stale_s: float = Field(5.0, ge=0.5, le=50)


class EstimationConfig(Section):
    """EKF of eq. 18 on (dz, z, V0, chi): priors, noises and the innovation gate."""

    v0_prior_m3: float = 1.1e-4
    chi_prior_m2: float = 0.9e-6
    v0_sigma_m3: float = Field(4e-5, gt=0, le=1e-3)
    chi_sigma_m2: float = Field(2e-6, gt=0, le=1e-4)
    depth_noise_m: float = Field(2e-3, gt=0, le=0.1)
    acceleration_noise_m_s2: float = Field(2e-5, gt=0, le=0.01)
    v0_drift_m3_per_sqrt_s: float = Field(2e-9, ge=0, le=1e-6)
    chi_drift_m2_per_sqrt_s: float = Field(2e-10, ge=0, le=1e-7)
    gate_sigmas: float = Field(5.0, gt=0, le=100)
    reacquire_samples: int = Field(5, ge=3, le=100)
    reacquire_tolerance_m: float = Field(0.02, gt=0, le=1)
    max_prediction_s: float = Field(20.0, gt=0, le=3600)
    surface_gate_m: float = Field(0.5, gt=0, le=5)
    surface_samples: int = Field(10, ge=2, le=1000)
    surface_still_pa_s: float = Field(50.0, gt=0, le=1e5)
    prediction_noise_m_s2: float = Field(3e-3, ge=0, le=1)
    max_prediction_sigma_m: float = Field(0.06, gt=0, le=10)
    max_hold_s: float = Field(0.1, gt=0, le=60)
    max_rejects: int = Field(3, ge=1, le=100)
    chi_drift_m2_per_sqrt_m: float = Field(1e-8, ge=0, le=1e-5)
    regain_s: float = Field(3.0, ge=0, le=600)
    """After a spell without a valid estimate for want of readings (prediction too long
    or too uncertain), valid again only once readings have come for this long, none
    more than `ekf.REGAIN_GAP_S` apart: one reading fixes the depth, not the velocity."""
    """Random walk of the compressibility's slope per metre travelled, about the current
    depth (the equilibrium volume there is kept): the float is more compressible deep
    than a linear chi says (paper 5.1), so the local slope changes with depth."""


class ControlConfig(Section):
    """State feedback of eq. 17 on the vector field of eq. 13, and the sinking FSM."""

    alpha_m: float = Field(1.0, gt=0, le=1000)
    pole_s: float = Field(-1.0, ge=-100, lt=0)
    transition_depth_m: float = Field(0.3, gt=0, le=5)
    limit_velocity_m_s: float = Field(0.04, gt=0, le=1)
    sink_rate_m3_s: float = Field(1.431e-6, gt=0, le=1e-3)
    departure_depth_m: float = Field(0.01, gt=0, le=1)
    integral_gain: float = Field(0.0, ge=0, le=1)
    integral_limit_m: float = Field(0.2, gt=0, le=10)
    deadband_ticks: float = Field(0.6, ge=0, le=50)
    velocity_interval_fraction: float = Field(0.25, ge=0, lt=1)
    surface_depth_m: float = Field(0.1, gt=0, le=2)
    surface_settle_s: float = Field(30.0, ge=0, le=3600)
    pressure_stale_s: float = Field(1.0, gt=0, le=60)
    hold_buoyancy_m3: float = Field(7.16e-7, ge=0, le=1e-4)
    hold_creep_m3_s: float = Field(2e-7, ge=0, le=1e-4)
    """Blind under water (`hold`), the piston never goes in: it goes out until the float
    is `hold_buoyancy_m3` lighter than neutral at its estimated depth, a margin that
    grows by `hold_creep_m3_s` each second blind (the model the estimate predicts with
    is wrong by more, the longer it predicts)."""


class MissionLimits(Section):
    """Bounds every mission is checked against before the float dives."""

    max_depth_m: float = Field(50.0, gt=0, le=11_000)
    max_limit_velocity_m_s: float = Field(0.3, gt=0, le=1)
    max_surface_wait_s: float = Field(600.0, gt=0, le=86_400)
    chi_margin: float = Field(1.5, ge=1, le=10)
    """Stops are limited to where the piston still compensates `[float] chi_m2` times
    this: the float is more compressible deep than its linear chi says, and chi is known
    to tens of percent; without a margin the piston has no authority left there."""
    spool_dir: str | None = Field(None, min_length=1, max_length=4096)
    """Missions dropped here are run (docs/mission.md "The spool"); with `--serve` and
    `--state-dir` it defaults to `<state-dir>/spool`."""


class SafetyConfig(Section):
    """The safety supervisor: when the float gives up and surfaces (docs/safety.md)."""

    depth_margin_m: float = Field(1.0, gt=0, le=50)
    max_estimate_outage_s: float = Field(30.0, gt=0, le=600)
    max_piston_outage_s: float = Field(10.0, gt=0, le=600)
    ascent_time_factor: float = Field(2.0, ge=1, le=10)
    surfaced_s: float = Field(60.0, gt=0, le=3600)
    max_humidity_pct: float = Field(70.0, gt=0, le=100)
    max_internal_pressure_pa: float = Field(85_000.0, ge=10_000, le=200_000)
    min_pack_v: float = Field(10.0, ge=0, le=60)
    confirm_samples: int = Field(3, ge=1, le=100)
    preflight_s: float = Field(30.0, ge=0, le=3600)
    """How long the required devices (pressure, piston, power) are given to answer as
    expected at start before the daemon refuses the mission."""
    depth_limit_s: float = Field(3.0, ge=0, le=60)
    piston_switches_s: float = Field(3.0, ge=0, le=60)
    max_hull_pressure_rise_mbar: float = Field(20.0, gt=0, le=1000)
    """Hull pressure above what its temperature explains (the gas law, from the first
    reading): water taking the air's room."""
    energy_factor: float = Field(1.5, ge=1, le=10)
    energy_reserve_wh: float = Field(10.0, ge=0, le=10_000)
    seafloor_s: float = Field(20.0, gt=0, le=3600)
    seafloor_velocity_m_s: float = Field(0.1, gt=0, le=1)
    max_control_silence_s: float = Field(5.0, ge=1, le=600)
    max_overrun_s: float = Field(600.0, ge=0, le=86_400)
    min_free_disk_mb: float = Field(100.0, ge=0, le=1e7)
    max_no_fix_s: float = Field(900.0, gt=0, le=86_400)
    max_loop_lag_s: float = Field(1.0, gt=0, le=600)
    max_abs_chi_m2: float = Field(2e-5, gt=0, le=MAX_CHI_M2)
    """The EKF's compressibility estimate beyond +/- this (about 20 times the prior) has
    diverged: the control law built on it cannot be trusted (rule `estimator_diverged`)."""
    estimator_diverged_s: float = Field(3.0, ge=0, le=600)
    max_silence_s: float = Field(2.0, gt=0, le=600)
    max_battery_silence_s: float = Field(30.0, gt=0, le=3600)
    disabled_rules: tuple[str, ...] = Field((), max_length=64)
    """Rule ids switched off (docs/safety.md): a warning names them at every start."""

    @field_validator("disabled_rules")
    @classmethod
    def _known_rules(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        from seabotd.safety.rules import RULES

        unknown = [r for r in value if r not in RULES]
        if unknown:
            raise ValueError(
                f"unknown safety rule {', '.join(map(repr, unknown))} (known: {', '.join(RULES)})"
            )
        return value


class InternalSensorConfig(Section):
    """Bosch BME280 inside the hull: pressure, temperature, humidity (leak detection)."""

    backend: Backend = "sim"
    address: int = Field(0x76, ge=0x03, le=0x77)
    period_s: float = Field(1.0, ge=0.05, le=60)
    timeout_s: float = Field(0.5, ge=0.001, le=60)


class WaterTemperatureConfig(Section):
    """TSYS01 water temperature sensor behind its bridge microcontroller."""

    backend: Backend = "sim"
    address: int = Field(0x45, ge=0x03, le=0x77)
    period_s: float = Field(1.0, ge=0.1, le=60)
    conversion_wait_s: float = Field(0.06, ge=0, le=1)
    timeout_s: float = Field(0.5, ge=0.001, le=60)


class PowerConfig(Section):
    """Power board (PIC, firmware 0x09): battery voltages, sleep, LED, its Pi watchdog."""

    backend: Backend = "sim"
    address: int = Field(0x39, ge=0x03, le=0x77)
    period_s: float = Field(5.0, ge=0.1, le=60)
    timeout_s: float = Field(0.5, ge=0.001, le=60)
    watchdog_min: int = Field(60, ge=1, le=255)
    cells_per_pack: int = Field(3, ge=1, le=12)


class ThrustersConfig(Section):
    """Thruster board (PIC, firmware 0x05): two ESCs, PWM 110..190, 150 = stop."""

    backend: Backend = "sim"
    address: int = Field(0x20, ge=0x03, le=0x77)
    refresh_s: float = Field(1.0, ge=0.05, le=2.5)
    timeout_s: float = Field(0.5, ge=0.001, le=60)
    command_stale_s: float = Field(2.0, ge=0.1, le=2.5)
    """A running command not renewed this long stops the thrusters (navigation renews
    it at 2 Hz): the board's watchdog is fed only while navigation is alive."""
    power_w: float = Field(30.0, ge=0, le=10_000)
    """Electrical power of one thruster at full effort (for `mission check`)."""
    cruise_speed_m_s: float = Field(0.4, gt=0, le=10)
    """The float's speed over water under its thrusters (for `mission check`)."""


class GnssConfig(Section):
    """GNSS receiver, NMEA 0183 on a serial port."""

    backend: Backend = "sim"
    port: str = Field("/dev/ttyAMA0", min_length=1, max_length=255)
    baud: Literal[4800, 9600, 19200, 38400, 57600, 115200] = 9600
    timeout_s: float = Field(3.0, ge=0.1, le=60)


class ImuConfig(Section):
    """ICM-20948 on SPI (its AK09916 magnetometer behind the chip's own I2C master): the
    float's attitude and its heading at the surface.

    `hard_iron_ut` is subtracted from each magnetometer reading, then `soft_iron` (a 3x3
    matrix, row by row) is applied: `seabotd calibrate imu` measures both.
    `declination_deg` (east positive) turns the magnetic heading into a true one.
    """

    backend: Backend = "sim"
    spi_bus: int = Field(0, ge=0, le=15)
    spi_chip_select: int = Field(0, ge=0, le=7)
    spi_speed_hz: int = Field(1_000_000, ge=100_000, le=7_000_000)
    period_s: float = Field(0.1, ge=0.01, le=10)
    submerged_period_s: float = Field(1.0, ge=0.01, le=60)
    timeout_s: float = Field(0.5, ge=0.001, le=60)
    declination_deg: float = Field(0.0, ge=-180, le=180)
    hard_iron_ut: tuple[float, float, float] = (0.0, 0.0, 0.0)
    soft_iron: tuple[float, float, float, float, float, float, float, float, float] = (
        1.0, 0.0, 0.0,
        0.0, 1.0, 0.0,
        0.0, 0.0, 1.0,
    )  # fmt: skip

    @field_validator("hard_iron_ut")
    @classmethod
    def _hard_iron(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(math.isfinite(v) and abs(v) <= 2000.0 for v in value):
            raise ValueError("each offset must be finite and within +-2000 uT")
        return value

    @field_validator("soft_iron")
    @classmethod
    def _soft_iron(cls, value: tuple[float, ...]) -> tuple[float, ...]:
        if not all(math.isfinite(v) and abs(v) <= 100.0 for v in value):
            raise ValueError("each term must be finite and within +-100")
        a = value
        det = (
            a[0] * (a[4] * a[8] - a[5] * a[7])
            - a[1] * (a[3] * a[8] - a[5] * a[6])
            + a[2] * (a[3] * a[7] - a[4] * a[6])
        )
        if abs(det) < 1e-6:
            raise ValueError("the matrix is singular: it would flatten the field")
        return value


class ModemConfig(Section):
    """Iridium SBD modem (9602/9603) on a serial port, powered through a GPIO line."""

    backend: Backend = "sim"
    port: str = Field("/dev/ttyUSB0", min_length=1, max_length=255)
    baud: Literal[4800, 9600, 19200, 38400, 57600, 115200] = 19200
    timeout_s: float = Field(5.0, ge=0.1, le=600)
    power_gpio_chip: str = Field("/dev/gpiochip0", min_length=1, max_length=255)
    power_gpio_line: int = Field(17, ge=0, le=511)


ZENOH_PROTOCOLS = (
    "tcp",
    "udp",
    "tls",
    "quic",
    "ws",
    "unixsock-stream",
    "unixpipe",
    "serial",
    "vsock",
)
"""The link protocols of a Zenoh endpoint."""
_PORTED = frozenset(("tcp", "udp", "tls", "quic", "ws"))


def endpoint_problem(text: str) -> str | None:
    """Why `text` is not a Zenoh endpoint (`<protocol>/<address>[?<metadata>][#<config>]`,
    e.g. tcp/192.168.1.10:7447, an IP protocol's address a host and a port 0..65535;
    a `?` or `#` part not empty), or None. Static bad input, said at once: Zenoh itself
    refused `foo/bar` and port 99999 only when the session opened (a warning, 10 s
    later), or never."""
    proto, sep, rest = text.partition("/")
    if not sep or not rest or any(c.isspace() for c in text):
        return f"{text!r} is not a Zenoh endpoint <protocol>/<address> (e.g. tcp/192.168.1.10:7447)"
    if proto not in ZENOH_PROTOCOLS:
        return f"{text!r}: unknown protocol {proto!r} (one of {', '.join(ZENOH_PROTOCOLS)})"
    rest, hash_, config = rest.partition("#")
    rest, query, metadata = rest.partition("?")
    if (hash_ and not config) or (query and not metadata) or not rest:
        # Zenoh refuses these when the session opens (the daemon warned for ever, exit 0).
        return f"{text!r}: an empty address, ?metadata or #config part"
    if proto in _PORTED:
        host, colon, port = rest.rpartition(":")
        if not colon or not host or host == "[]":
            return f"{text!r}: no host:port"
        if not (port.isascii() and port.isdigit()) or int(port) > 65535:
            return f"{text!r}: port {port!r} is not a number 0..65535"
        if host.startswith("[") != host.endswith("]"):
            return f"{text!r}: {host!r} is no host (an IPv6 address goes in [brackets])"
    return None


def _endpoint(text: str) -> str:
    problem = endpoint_problem(text)
    if problem is not None:
        raise ValueError(problem)
    return text


Endpoint = Annotated[str, Field(max_length=255), AfterValidator(_endpoint)]
"""A Zenoh endpoint: `<protocol>/<address>`, e.g. tcp/192.168.1.10:7447."""


class ZenohConfig(Section):
    """The Zenoh session: telemetry out, commands in (docs/zenoh.md)."""

    enabled: bool = False
    """Off in the bundled configuration, so that a bench run stays off the network;
    `--zenoh` or `--connect` turns it on. A float at sea enables it in its own file."""
    mode: Literal["peer", "client"] = "peer"
    listen: tuple[Endpoint, ...] = Field((), max_length=16)
    connect: tuple[Endpoint, ...] = Field((), max_length=16)
    multicast_scouting: bool = True
    rate_hz: float = Field(2.0, ge=0, le=100)
    """Each telemetry topic at most this often in wall-clock time (0: every message).
    Events (device health, commands, log lines, set point changes) always go out."""
    flush_period_s: float = Field(0.2, ge=0.01, le=60)
    reopen_s: float = Field(5.0, ge=0.1, le=3600)
    """Retry period of a session that could not open (client mode without a router)."""


class NavigationConfig(Section):
    """Surface navigation to a waypoint's `goto` (docs/navigation.md)."""

    law: Literal["tanh_sawtooth", "heading_pd"] = "tanh_sawtooth"
    period_s: float = Field(0.5, ge=0.05, le=10)
    forward_effort: float = Field(1.0, ge=0, le=1)
    heading_gain_per_deg: float = Field(0.02, ge=0, le=1)
    sawtooth_gain: float = Field(3.6, ge=0, le=180)
    rate_gain_s_per_deg: float = Field(0.04, ge=0, le=1)
    approach_distance_m: float = Field(10.0, ge=0.1, le=10_000)
    hysteresis_factor: float = Field(1.5, ge=1, le=10)
    station_keeping: bool = True
    fix_timeout_s: float = Field(3.0, ge=0.1, le=60)
    heading_timeout_s: float = Field(1.0, ge=0.05, le=60)
    course_min_speed_m_s: float = Field(0.2, ge=0, le=10)
    course_forward_effort: float = Field(0.6, ge=0, le=1)
    depth_timeout_s: float = Field(2.0, ge=0.1, le=60)


class IridiumConfig(Section):
    """Iridium SBD sessions (docs/iridium.md): telemetry out, missions and commands in."""

    enabled: bool = True
    key_file: str | None = Field(None, min_length=1, max_length=4096)
    """The float's MT key (the format of `[commands] key_file`); without it every MT
    message is refused (and named so in the next MO)."""
    counter_file: str | None = Field(None, min_length=1, max_length=4096)
    """Where the last accepted MT counter is kept across restarts (else in memory)."""
    session_budget_s: float = Field(600.0, ge=30, le=7200)
    """The longest one session may take (a surface leg's own end comes first)."""
    idle_period_s: int = Field(3600, ge=60, le=86_400)
    """At the surface after an emergency, a session at least this often."""
    fix_wait_s: float = Field(120.0, ge=0, le=3600)
    """Before the MO is written, a fresh GNSS fix is awaited this long at most (its
    position goes in the MO; without one the MO says "no fix")."""
    min_signal: int = Field(2, ge=0, le=5)
    signal_wait_s: float = Field(60.0, ge=0, le=3600)
    backoff_initial_s: float = Field(5.0, gt=0, le=600)
    backoff_max_s: float = Field(60.0, gt=0, le=3600)
    sbdix_timeout_s: float = Field(90.0, ge=10, le=600)


class SimIridiumConfig(Section):
    """The simulated Iridium modem and sky."""

    sbdix_s: float = Field(8.0, ge=0, le=600)
    """How long an SBDIX takes (a slow sky: 20 s or more)."""
    failure_probability: float = Field(0.0, ge=0, le=1)
    """A flaky sky: the chance an SBDIX with service fails anyway."""
    corrupt_mt_probability: float = Field(0.0, ge=0, le=1)
    no_service: bool = False
    """No sky at all (status 32 at every attempt)."""
    ring_in_reply: bool = False
    csq: int = Field(5, ge=0, le=5)


class CommandsConfig(Section):
    """Signed commands (Zenoh now, Iridium later): without a key every command is refused."""

    key_file: str | None = Field(None, min_length=1, max_length=4096)
    counter_file: str | None = Field(None, min_length=1, max_length=4096)
    """Where the last accepted command counter is kept across restarts (else in memory:
    a command replayed after a restart would be accepted once more)."""


QUEUE_PER_FLUSH_S = 200.0
"""`[recorder] queue_size` per second of `flush_period_s`, at least."""


class RecorderConfig(Section):
    """MCAP recorder (docs/telemetry.md): flushes, rotation, room, recovery, log lines."""

    enabled: bool = True
    flush_period_s: float = Field(1.0, ge=0.05, le=3600)
    """Chunks ended and fsynced this often (wall clock): what a power cut loses."""
    queue_size: int = Field(100_000, ge=100, le=10_000_000)
    rotate_bytes: int = Field(64 * 2**20, ge=0, le=2**40)
    """A new file once the current one holds this much (0: never; else >= 64 KiB)."""
    rotate_s: float = Field(3600.0, ge=0, le=7 * 86_400)
    """A new file after this long of wall-clock time (0: never; else >= 1 s)."""
    max_dir_bytes: int = Field(2 * 2**30, ge=0, le=2**50)
    """The oldest logs removed past this much in the log directory (0: never; else
    >= 1 MiB)."""
    recover_s: float = Field(30.0, ge=0, le=3600)
    """At most this long recovering unfinished logs at start (0: not at all)."""
    log_level: Literal["debug", "info", "warning", "error", "off"] = "warning"
    """The ``seabotd`` loggers' lines recorded from this level up (off: none)."""

    @field_validator("rotate_bytes")
    @classmethod
    def _rotate_bytes(cls, value: int) -> int:
        if 0 < value < 64 * 1024:
            raise ValueError("0 (never) or at least 65536 bytes")
        return value

    @field_validator("rotate_s")
    @classmethod
    def _rotate_s(cls, value: float) -> float:
        if 0 < value < 1.0:
            raise ValueError("0 (never) or at least 1 s")
        return value

    @field_validator("max_dir_bytes")
    @classmethod
    def _max_dir_bytes(cls, value: int) -> int:
        if 0 < value < 2**20:
            raise ValueError("0 (no limit) or at least 1048576 bytes (1 MiB)")
        return value

    @model_validator(mode="after")
    def _queue_holds_a_period(self) -> RecorderConfig:
        # The queue is drained once a flush period: it must hold what the daemon
        # publishes meanwhile (about 60 messages a second, more at the surface), with
        # room to spare; 100 for an hour dropped 99 % of a run.
        least = math.ceil(QUEUE_PER_FLUSH_S * self.flush_period_s)
        if self.queue_size < least:
            raise ValueError(
                f"queue_size {self.queue_size} cannot hold flush_period_s = "
                f"{self.flush_period_s:g} s of messages: at least {least} "
                f"({QUEUE_PER_FLUSH_S:g} a second of the period)"
            )
        return self


class FaultConfig(Section):
    """One injected fault: on `device`, of `kind`, from `start_s` for `duration_s` (sim time;
    omitted: for good). The devices and the kinds each can suffer are `seabotd.devices`'s;
    "off" is the same fault as "nack" (the device does not answer).

    Three kinds take parameters (`seabotd.devices.FAULT_PARAMETERS`), which every other
    kind refuses (unless at their defaults): "wrong" (readings value * `scale` + `bias`,
    in the unit of the quantity the device measures; at least one of the two must change
    it), "slow" (every transfer takes `latency_s` longer, required) and "intermittent"
    (each transfer fails with `drop_probability`, required)."""

    device: str = Field(max_length=64)
    kind: str = Field(max_length=64)
    start_s: float = Field(ge=0)
    duration_s: float | None = Field(None, gt=0)
    bias: float = Field(0.0, ge=-1e6, le=1e6)
    """"wrong": added to the reading (Pa, %RH, degC or V) after `scale`."""
    scale: float = Field(1.0, gt=0, le=100)
    """"wrong": the reading's gain."""
    latency_s: float | None = Field(None, gt=0, le=30)
    """"slow": how much longer every transfer takes."""
    drop_probability: float | None = Field(None, gt=0, le=1)
    """"intermittent": the chance that a transfer fails."""

    @model_validator(mode="after")
    def _kind_of_device(self) -> FaultConfig:
        from seabotd.devices import BY_ID, FAULT_PARAMETERS

        spec = BY_ID.get(self.device)
        if spec is None:
            raise ValueError(f"unknown device {self.device!r} (known: {', '.join(BY_ID)})")
        if self.kind not in spec.faults:
            raise ValueError(
                f"the {spec.title} cannot suffer {self.kind!r} "
                f"(it can: {', '.join(sorted(spec.faults))})"
            )
        takes = FAULT_PARAMETERS.get(self.kind, ())
        # A parameter at its default is no parameter: a configuration dumped and validated
        # again (the command line's overrides) writes every field out.
        given = {
            "bias": self.bias != 0.0,
            "scale": self.scale != 1.0,
            "latency_s": self.latency_s is not None,
            "drop_probability": self.drop_probability is not None,
        }
        for name, value_given in given.items():
            if value_given and name not in takes:
                owner = next(k for k, names in FAULT_PARAMETERS.items() if name in names)
                raise ValueError(
                    f"{name} is not a parameter of kind {self.kind!r}: only {owner!r} takes it"
                )
        if self.kind == "wrong" and self.bias == 0.0 and self.scale == 1.0:
            raise ValueError(
                "kind 'wrong' needs bias != 0 or scale != 1 (the reading becomes "
                "value * scale + bias; as given it would be right)"
            )
        if self.kind == "slow" and self.latency_s is None:
            raise ValueError("kind 'slow' needs latency_s (seconds added to every transfer)")
        if self.kind == "intermittent" and self.drop_probability is None:
            raise ValueError(
                "kind 'intermittent' needs drop_probability (the chance a transfer fails)"
            )
        if self.kind == "off":
            object.__setattr__(self, "kind", "nack")
        return self


class SimConfig(Section):
    """The *true* simulated float, which the estimator does not know.

    `start_utc` is the simulated UTC at start; by default one minute before a mission
    scheduled at a fixed time, or the current time for a mission starting "now".
    """

    piston_offset_m3: float = Field(1.503e-4, ge=-0.1, le=0.1)
    chi_m2: float = Field(2.0e-6, ge=-1e-3, le=1e-3)
    chi2_m: float = Field(2.0e-8, ge=-1e-3, le=1e-3)
    drag_coefficient: float = Field(1.0, ge=0.01, le=10)
    water_density_kg_m3: float = Field(1025.0, ge=900, le=1300)
    waterline_area_m2: float = Field(5e-3, gt=0, le=10)
    surface_damping_s_inv: float = Field(1.0, ge=0, le=100)
    atmospheric_pressure_pa: float = Field(101325.0, ge=50_000, le=150_000)
    water_temperature_c: float = Field(15.0, ge=-20, le=85)
    pressure_noise_pa: float = Field(10.0, ge=0, le=10_000)
    piston_speed_ticks_s: float = Field(20.0, gt=0, le=10_000)
    physics_step_s: float = Field(0.05, gt=0, le=0.1)
    seed: int = 1
    start_utc: str | None = None
    start_lat_deg: float = Field(48.1983, ge=-90, le=90)
    start_lon_deg: float = Field(-3.0168, ge=-180, le=180)
    current_east_m_s: float = Field(0.0, ge=-5, le=5)
    current_north_m_s: float = Field(0.0, ge=-5, le=5)
    deep_water_temperature_c: float = Field(10.0, ge=-5, le=40)
    thermocline_depth_m: float = Field(15.0, ge=0, le=1000)
    thermocline_width_m: float = Field(3.0, gt=0, le=1000)
    leak_m3_s: float = Field(0.0, ge=0, le=1e-4)
    leak_start_s: float = Field(0.0, ge=0, le=1e7)
    battery_soc: float = Field(1.0, ge=0, le=1)
    battery_drain_w: float = Field(0.0, ge=0, le=1000)
    """An extra constant electrical load (a short, a stuck heater) on the batteries, in W,
    from `battery_drain_start_s`."""
    battery_drain_start_s: float = Field(0.0, ge=0, le=1e7)
    seafloor_depth_m: float | None = Field(None, gt=0, le=11_000)
    """The bottom (None: none): the hull rests on it while it is heavy, and lifts off as
    soon as it is buoyant."""
    start_heading_deg: float = Field(0.0, ge=0, lt=360)
    magnetic_field_ut: float = Field(48.0, gt=0, le=100)
    magnetic_inclination_deg: float = Field(64.0, ge=-90, le=90)
    magnetic_declination_deg: float = Field(-0.5, ge=-180, le=180)
    imu_hard_iron_ut: tuple[float, float, float] = (12.0, -7.5, 4.0)
    imu_soft_iron: tuple[float, float, float, float, float, float, float, float, float] = (
        1.05, 0.02, 0.0,
        0.02, 0.97, 0.01,
        0.0, 0.01, 1.0,
    )  # fmt: skip
    wave_tilt_deg: float = Field(2.0, ge=0, le=45)
    thruster_speed_m_s: float = Field(0.5, ge=0, le=5)
    thruster_turn_rate_deg_s: float = Field(20.0, ge=0, le=360)
    iridium: SimIridiumConfig = Field(default_factory=SimIridiumConfig)
    faults: tuple[FaultConfig, ...] = ()

    @field_validator("start_utc")
    @classmethod
    def _utc(cls, value: str | None) -> str | None:
        if value is not None:
            from seabotd.clock import parse_utc

            try:
                parse_utc(value)
            except ValueError as exc:
                raise ValueError(f"not an RFC 3339 UTC time: {exc}") from None
        return value


class Config(Section):
    """The whole daemon configuration; each task receives only its own section."""

    version: int = CONFIG_VERSION
    float_id: str = Field("seabot1", max_length=64, pattern=r"^[A-Za-z0-9_-]+$")
    float: FloatConfig = Field(default_factory=FloatConfig)
    hull: HullConfig = Field(default_factory=HullConfig)
    design: DesignConfig = Field(default_factory=DesignConfig)
    i2c: I2cConfig = Field(default_factory=I2cConfig)
    pressure_sensor: PressureSensorConfig = Field(default_factory=PressureSensorConfig)
    piston: PistonConfig = Field(default_factory=PistonConfig)
    estimation: EstimationConfig = Field(default_factory=EstimationConfig)
    control: ControlConfig = Field(default_factory=ControlConfig)
    mission: MissionLimits = Field(default_factory=MissionLimits)
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    internal_sensor: InternalSensorConfig = Field(default_factory=InternalSensorConfig)
    water_temperature: WaterTemperatureConfig = Field(default_factory=WaterTemperatureConfig)
    power: PowerConfig = Field(default_factory=PowerConfig)
    thrusters: ThrustersConfig = Field(default_factory=ThrustersConfig)
    gnss: GnssConfig = Field(default_factory=GnssConfig)
    imu: ImuConfig = Field(default_factory=ImuConfig)
    modem: ModemConfig = Field(default_factory=ModemConfig)
    zenoh: ZenohConfig = Field(default_factory=ZenohConfig)
    commands: CommandsConfig = Field(default_factory=CommandsConfig)
    iridium: IridiumConfig = Field(default_factory=IridiumConfig)
    navigation: NavigationConfig = Field(default_factory=NavigationConfig)
    recorder: RecorderConfig = Field(default_factory=RecorderConfig)
    sim: SimConfig = Field(default_factory=SimConfig)

    @model_validator(mode="after")
    def _version(self) -> Config:
        if self.version > CONFIG_VERSION:
            raise ValueError(
                f"version {self.version} is from a newer seabotd (this one reads {CONFIG_VERSION})"
            )
        if self.version < 1:
            raise ValueError("version must be >= 1")
        return self

    @model_validator(mode="after")
    def _addresses(self) -> Config:
        taken: dict[int, str] = {}
        for name in (
            "pressure_sensor",
            "piston",
            "internal_sensor",
            "water_temperature",
            "power",
            "thrusters",
        ):
            address = getattr(self, name).address
            if address in taken:
                raise ValueError(
                    f"{name}.address 0x{address:02x} is {taken[address]}'s too: two devices "
                    "cannot share an I2C address"
                )
            taken[address] = name
        return self

    @model_validator(mode="after")
    def _priors(self) -> Config:
        # V0 is the piston's offset from neutral at tick 0 (V_p = V_m + V0, V_m in
        # [-stroke, 0]): a float that can both float and sink has V0 within the stroke.
        # A prior far outside it is a typo that would throw the EKF off on its first step.
        stroke = self.float.piston_stroke_ticks * self.float.piston_tick_volume_m3
        v0 = self.estimation.v0_prior_m3
        if not -stroke <= v0 <= 2.0 * stroke:
            raise ValueError(
                f"estimation.v0_prior_m3 = {v0:g} is outside [-{stroke:.3g}, {2 * stroke:.3g}] "
                "m3 (minus one to two piston strokes): not a float this piston can trim"
            )
        chi = self.estimation.chi_prior_m2
        if not 0.0 <= chi <= MAX_CHI_M2:
            raise ValueError(f"estimation.chi_prior_m2 = {chi:g} is outside [0, {MAX_CHI_M2:g}] m2")
        if chi > self.safety.max_abs_chi_m2:
            raise ValueError(
                f"estimation.chi_prior_m2 = {chi:g} is beyond safety.max_abs_chi_m2 = "
                f"{self.safety.max_abs_chi_m2:g}: the estimator would be taken as diverged"
            )
        return self

    @model_validator(mode="after")
    def _timing(self) -> Config:
        # Waits that another rule cuts short: the float would surface for nothing.
        regain, outage = self.estimation.regain_s, self.safety.max_estimate_outage_s
        if regain >= outage:
            raise ValueError(
                f"estimation.regain_s = {regain:g} s is not below safety.max_estimate_outage_s"
                f" = {outage:g} s: any blind spell would end in an ascent"
            )
        period, silence = self.pressure_sensor.period_s, self.safety.max_control_silence_s
        if period >= silence:
            raise ValueError(
                f"pressure_sensor.period_s = {period:g} s is not below "
                f"safety.max_control_silence_s = {silence:g} s: control runs once a reading, "
                "and safety would take it for stalled"
            )
        # Blind, the float must end up lighter than neutral, by more than the piston
        # can resolve: a margin within two ticks may leave it heavy and sinking on.
        margin, tick = self.control.hold_buoyancy_m3, self.float.piston_tick_volume_m3
        if margin < 2.0 * tick:
            raise ValueError(
                f"control.hold_buoyancy_m3 = {margin:g} m3 is below two piston ticks "
                f"(float.piston_tick_volume_m3 = {tick:g} m3, so {2.0 * tick:g} m3): blind, "
                "the float would not be surely lighter than neutral"
            )
        return self


def format_validation_error(
    source: str, err: ValidationError, only: Collection[str] | None = None
) -> str:
    """One line per problem: `file: key.path: reason` (pydantic's "Value error, " left
    out: the reason is ours). `only`: the problems of these top-level keys alone."""
    lines = []
    for e in err.errors():
        if only is not None and (not e["loc"] or e["loc"][0] not in only):
            continue
        loc = ".".join(str(p) for p in e["loc"])
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        elif e["type"] == "value_error":
            msg = msg.removeprefix("Value error, ")
        # A check across sections names its keys itself ("control.x = ... is below ...").
        lines.append(f"{source}: {loc}: {msg}" if loc else f"{source}: {msg}")
    return "; ".join(lines)


def read_toml(path: Path, error: type[Exception], regular_only: bool = False) -> dict[str, Any]:
    """Read a TOML file, turning every failure into `error` with a one-line message.

    At most `MAX_FILE_BYTES` are accepted: a larger file, or an endless one such as
    /dev/zero, is refused after reading one byte more than that.
    """
    data = read_capped(path, MAX_FILE_BYTES, "a TOML file to read", error, regular_only)
    try:
        # A byte order mark (some Windows editors write one) is no TOML, but harmless.
        text = data.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError:
        raise error(f"{path}: not UTF-8 text") from None
    return loads_toml(text, str(path), error)


def loads_toml(text: str, source: str, error: type[Exception]) -> dict[str, Any]:
    """TOML text (a file's, or a mission uploaded over a link) as data; every failure
    is `error` with a one-line message naming `source`."""
    try:
        return tomllib.loads(text)
    except RecursionError:
        # tomllib recurses into nested arrays and inline tables: a small text of
        # `[[[[...` would otherwise be a traceback.
        raise error(f"{source}: malformed TOML: nested too deeply to read") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: malformed TOML: {exc}") from None
    except ValueError as exc:
        # Not a TOMLDecodeError: an integer of more than 4300 digits (Python's limit on
        # converting one) raised from inside tomllib.
        raise error(f"{source}: malformed TOML: {exc}") from None


def load_config(path: Path | None = None) -> Config:
    """Load and validate a config file; None gives the bundled reference float."""
    if path is None:
        return Config()
    data = read_toml(path, ConfigError)
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(str(path), exc)) from None

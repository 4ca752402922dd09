"""The registry of the float's devices: one row per device, shared by the configuration
(its section and backend), fault injection (the kinds each device can suffer), the
simulated world (which emulator stands in for it) and `seabotd probe`.

Adding a device is adding a row here, a codec and task in `seabotd.drivers`, and an
emulator in `seabotd.sim`; `tests/test_devices.py` checks that every row has all three.
"""

from __future__ import annotations

from typing import Literal

from seabotd.immutable import immutable

BusKind = Literal["i2c", "serial", "spi"]

COMMON_FAULTS = frozenset({"off", "nack", "garbage", "stuck", "slow"})
"""What every device can do wrong: stop answering ("off" and its I2C name "nack"),
answer garbage, freeze on its last answer, or answer late ("slow": every transfer takes
`latency_s` longer)."""
INTERMITTENT = frozenset({"intermittent"})
"""Each transfer fails (a NACK; a dropped sentence on the GNSS) with `drop_probability`:
every I2C device, the IMU and the GNSS receiver."""
WRONG = frozenset({"wrong"})
"""Plausible but wrong readings (value * `scale` + `bias`): the devices that measure one
quantity it makes sense to offset (pressure in Pa, humidity in %, water temperature in
degC, the packs' voltages in V)."""
FAULT_PARAMETERS: dict[str, tuple[str, ...]] = {
    "wrong": ("bias", "scale"),
    "slow": ("latency_s",),
    "intermittent": ("drop_probability",),
}
"""The `[[sim.faults]]` keys beyond device, kind, start_s and duration_s, per kind that
takes them (every other kind refuses them)."""


@immutable
class DeviceSpec:
    id: str
    """The device's name in `DeviceHealth`, `[[sim.faults]] device` and `probe`."""
    section: str
    """Its configuration section."""
    title: str
    bus: BusKind
    required: bool
    """The float must not dive without it (pressure, piston, power)."""
    faults: frozenset[str]
    """The fault kinds it can be given in `[[sim.faults]]`."""


DEVICES: tuple[DeviceSpec, ...] = (
    DeviceSpec(
        "pressure", "pressure_sensor", "external pressure sensor", "i2c", True,
        COMMON_FAULTS | INTERMITTENT | WRONG | {"identity"},
    ),
    DeviceSpec(
        "piston", "piston", "piston board", "i2c", True,
        COMMON_FAULTS | INTERMITTENT | {"jam", "identity", "switch_in"},
    ),
    DeviceSpec(
        "power", "power", "power board", "i2c", True,
        COMMON_FAULTS | INTERMITTENT | WRONG | {"identity", "drop"},
    ),
    DeviceSpec(
        "internal_sensor", "internal_sensor", "internal sensor", "i2c", False,
        COMMON_FAULTS | INTERMITTENT | WRONG | {"identity"},
    ),
    DeviceSpec(
        "water_temperature", "water_temperature", "water temperature", "i2c", False,
        COMMON_FAULTS | INTERMITTENT | WRONG,
    ),
    DeviceSpec(
        "thrusters", "thrusters", "thruster board", "i2c", False, COMMON_FAULTS | INTERMITTENT
    ),
    DeviceSpec("imu", "imu", "IMU", "spi", False, COMMON_FAULTS | INTERMITTENT | {"identity"}),
    DeviceSpec(
        "gnss", "gnss", "GNSS receiver", "serial", False, COMMON_FAULTS | INTERMITTENT | {"no_fix"}
    ),
    DeviceSpec("modem", "modem", "Iridium modem", "serial", False, COMMON_FAULTS | {"hang"}),
)  # fmt: skip

BY_ID: dict[str, DeviceSpec] = {d.id: d for d in DEVICES}
I2C_DEVICES: tuple[DeviceSpec, ...] = tuple(d for d in DEVICES if d.bus == "i2c")
FAULT_KINDS: frozenset[str] = frozenset().union(*(d.faults for d in DEVICES))


def device(device_id: str) -> DeviceSpec:
    """The row of `device_id`; KeyError names the known ones."""
    try:
        return BY_ID[device_id]
    except KeyError:
        raise KeyError(f"unknown device {device_id!r} (known: {', '.join(BY_ID)})") from None

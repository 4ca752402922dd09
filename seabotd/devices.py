"""The registry of the float's devices: one row per device, shared by the configuration
(its section and backend), fault injection (the kinds each device can suffer), the
simulated world (which emulator stands in for it) and `seabotd probe`.

Adding a device is adding a row here, a codec and task in `seabotd.drivers`, and an
emulator in `seabotd.sim`; `tests/test_devices.py` checks that every row has all three.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

BusKind = Literal["i2c", "serial", "spi"]

COMMON_FAULTS = frozenset({"off", "nack", "garbage", "stuck"})
"""What every device can do wrong: stop answering ("off" and its I2C name "nack"),
answer garbage, or freeze on its last answer."""


@dataclass(frozen=True, slots=True)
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
        COMMON_FAULTS | {"identity"},
    ),
    DeviceSpec(
        "piston", "piston", "piston board", "i2c", True, COMMON_FAULTS | {"jam", "identity"}
    ),
    DeviceSpec(
        "power", "power", "power board", "i2c", True, COMMON_FAULTS | {"identity", "drop"}
    ),
    DeviceSpec(
        "internal_sensor", "internal_sensor", "internal sensor", "i2c", False,
        COMMON_FAULTS | {"identity"},
    ),
    DeviceSpec(
        "water_temperature", "water_temperature", "water temperature", "i2c", False,
        COMMON_FAULTS,
    ),
    DeviceSpec(
        "thrusters", "thrusters", "thruster board", "i2c", False, COMMON_FAULTS
    ),
    DeviceSpec("imu", "imu", "IMU", "spi", False, COMMON_FAULTS | {"identity"}),
    DeviceSpec("gnss", "gnss", "GNSS receiver", "serial", False, COMMON_FAULTS | {"no_fix"}),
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

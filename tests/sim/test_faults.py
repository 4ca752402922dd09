"""Fault schedules: windows per device, half-open, first started wins."""

from __future__ import annotations

from seabotd.config import FaultConfig
from seabotd.sim.faults import FaultSchedule

FAULTS = (
    FaultConfig(device="pressure", kind="stuck", start_s=100.0, duration_s=50.0),
    FaultConfig(device="piston", kind="nack", start_s=10.0, duration_s=5.0),
    FaultConfig(device="pressure", kind="nack", start_s=10.0, duration_s=2.5),
    FaultConfig(device="pressure", kind="garbage", start_s=120.0, duration_s=100.0),
)


def test_windows_are_half_open_and_per_device() -> None:
    pressure = FaultSchedule(FAULTS, "pressure")
    assert pressure.active(0.0) is None
    assert pressure.active(9.999) is None
    assert pressure.active(10.0) == "nack"
    assert pressure.active(12.499) == "nack"
    assert pressure.active(12.5) is None
    assert pressure.active(100.0) == "stuck"
    assert pressure.active(149.999) == "stuck"
    assert pressure.active(150.0) == "garbage"
    assert pressure.active(219.999) == "garbage"
    assert pressure.active(220.0) is None
    assert pressure.active(1e9) is None


def test_overlap_goes_to_the_fault_that_started_first() -> None:
    pressure = FaultSchedule(FAULTS, "pressure")
    assert pressure.active(130.0) == "stuck"


def test_other_device_sees_only_its_faults() -> None:
    piston = FaultSchedule(FAULTS, "piston")
    assert piston.windows == ((10.0, 15.0, "nack"),)
    assert piston.active(11.0) == "nack"
    assert piston.active(100.0) is None


def test_windows_are_sorted_by_start() -> None:
    starts = [w[0] for w in FaultSchedule(FAULTS, "pressure").windows]
    assert starts == [10.0, 100.0, 120.0]


def test_no_faults() -> None:
    for schedule in (FaultSchedule((), "pressure"), FaultSchedule.none()):
        assert not schedule
        assert schedule.active(0.0) is None
        assert schedule.active(50.0) is None
    assert FaultSchedule(FAULTS, "pressure")
    assert not FaultSchedule(FAULTS, "thruster")

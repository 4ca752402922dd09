"""The arbiter: safety outranks the mission, which outranks control."""

from __future__ import annotations

from seabotd.messages import PistonCommand, SafetyStatus, ThrusterCommand
from seabotd.safety.arbiter import Arbiter, piston_command, thruster_command

REQUEST = PistonCommand(10.0, 1200, -6e-5, 1e-6, "control")
NOMINAL = SafetyStatus(9.0, False, "")
ABORT = SafetyStatus(9.0, False, "seafloor: ...", action="abort", rule="seafloor")
EMERGENCY = SafetyStatus(9.0, True, "leak: ...", action="emergency", rule="leak_humidity")
THRUST = ThrusterCommand(10.0, 0.6, -0.2)


def test_control_passes_without_an_emergency() -> None:
    assert piston_command(REQUEST, None) is REQUEST
    assert piston_command(REQUEST, NOMINAL) is REQUEST
    assert piston_command(REQUEST, ABORT) is REQUEST  # the mission surfaces through control


def test_an_emergency_sends_the_piston_out_whatever_control_asks() -> None:
    got = piston_command(REQUEST, EMERGENCY)
    assert (got.setpoint_ticks, got.mode, got.time_s) == (0, "emergency", 10.0)


def test_thrusters_only_at_the_surface_and_never_against_safety() -> None:
    assert thruster_command(THRUST, NOMINAL, at_surface=True) is THRUST
    for status, surface in ((NOMINAL, False), (ABORT, True), (EMERGENCY, True)):
        got = thruster_command(THRUST, status, at_surface=surface)
        assert (got.left, got.right) == (0.0, 0.0)


def test_the_arbiter_acts_on_a_verdict_without_control() -> None:
    """A stalled control task hands nothing: the emergency is issued by the verdict."""
    out: list[object] = []
    arbiter = Arbiter(out.append, at_surface=lambda: True)
    arbiter.thrusters(THRUST)
    arbiter.safety(NOMINAL)
    assert out == [THRUST]
    arbiter.safety(EMERGENCY)
    assert isinstance(out[1], PistonCommand) and out[1].mode == "emergency"
    assert isinstance(out[2], ThrusterCommand) and (out[2].left, out[2].right) == (0.0, 0.0)
    arbiter.safety(EMERGENCY)  # again at every verdict; the thrusters are stopped already
    assert len(out) == 4 and isinstance(out[3], PistonCommand)
    arbiter.piston(REQUEST)
    assert isinstance(out[4], PistonCommand) and out[4].mode == "emergency"
    assert arbiter.last_request_s == 10.0


def test_an_abort_stops_the_thrusters_once() -> None:
    out: list[object] = []
    arbiter = Arbiter(out.append, at_surface=lambda: True)
    arbiter.thrusters(THRUST)
    arbiter.safety(ABORT)
    arbiter.safety(ABORT)
    assert out[1:] == [ThrusterCommand(9.0, 0.0, 0.0)]
    arbiter.piston(REQUEST)
    assert out[-1] is REQUEST

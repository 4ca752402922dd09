"""The arbiter: the one place the final piston and thruster commands are issued.

Safety outranks the mission, which outranks control. Control and navigation do not
command the actuators: they hand their requests to the arbiter, which passes them on
as `PistonCommand` and `ThrusterCommand` unless safety says otherwise:

- an emergency: the piston fully out in the "emergency" mode (the piston task also
  writes the board's emergency register), the thrusters stopped; issued as soon as
  safety publishes its verdict, and again at every verdict and request, so a stalled
  or dead control task does not hold the float down;
- an abort: the mission surfaces through the control law (its requests pass), the
  thrusters are stopped;
- the thrusters run only while the float is at the surface.

No task and no queue: the arbiter acts in the call that hands it a request or a
verdict. It adds nothing of its own to feed the watchdogs: with control stalled and no
emergency, no command is issued and the piston board's own watchdog surfaces the
float. The decisions (`piston_command`, `thruster_command`) are pure.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from seabotd.messages import PistonCommand, SafetyStatus, ThrusterCommand

EMERGENCY_MODE = "emergency"
"""`PistonCommand.mode` of an emergency ascent (the board's emergency is commanded too)."""


def piston_command(request: PistonCommand, status: SafetyStatus | None) -> PistonCommand:
    """What the piston is commanded, from control's `request` and safety's verdict."""
    if status is not None and status.emergency:
        if request.mode == EMERGENCY_MODE and request.setpoint_ticks == 0:
            return request
        return PistonCommand(request.time_s, 0, 0.0, 0.0, EMERGENCY_MODE)
    return request


def thruster_command(
    request: ThrusterCommand, status: SafetyStatus | None, at_surface: bool
) -> ThrusterCommand:
    """What the thrusters are commanded: the request only at the surface, without an
    emergency or an abort."""
    stopped = not at_surface or (
        status is not None and (status.emergency or status.action == "abort")
    )
    return ThrusterCommand(request.time_s, 0.0, 0.0) if stopped else request


class Arbiter:
    """Call `piston` with control's requests, `thrusters` with navigation's, and
    `safety` with every verdict; the final commands go to `publish` (the bus)."""

    __slots__ = ("_at_surface", "_publish", "_status", "_thrusting", "last_request_s")

    def __init__(self, publish: Callable[[object], None], at_surface: Callable[[], bool]) -> None:
        self._publish = publish
        self._at_surface = at_surface
        self._status: SafetyStatus | None = None
        self._thrusting = False
        self.last_request_s = -math.inf
        """When control last handed a request (safety watches it for a stall)."""

    def safety(self, status: SafetyStatus) -> None:
        self._status = status
        if status.emergency:
            self._publish(PistonCommand(status.time_s, 0, 0.0, 0.0, EMERGENCY_MODE))
        if self._thrusting and (status.emergency or status.action == "abort"):
            self._thrusting = False
            self._publish(ThrusterCommand(status.time_s, 0.0, 0.0))

    def piston(self, request: PistonCommand) -> None:
        self.last_request_s = request.time_s
        self._publish(piston_command(request, self._status))

    def thrusters(self, request: ThrusterCommand) -> None:
        command = thruster_command(request, self._status, self._at_surface())
        self._thrusting = command.left != 0.0 or command.right != 0.0
        self._publish(command)

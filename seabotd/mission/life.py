"""The float's life from power-on to recovery, as a pure state machine.

    boot -> self_test -> idle <-> pre_dive -> mission -> end_of_mission -> ...
                      \\-> recovery                       ... -> pre_dive | idle | sleep | recovery

- boot: the daemon starts; its state directory says whether a mission was under way.
- self_test: the required devices answer with the right identity (`preflight`).
- idle: at the surface, GNSS, telemetry and Iridium on, waiting for a mission (only
  when serving; otherwise the daemon stops once it has nothing to run).
- pre_dive: a mission is there; before the first dive the float checks, at the surface,
  that its clock knows UTC, its batteries hold what the mission needs, its hull is dry
  and no emergency is latched (`pre_dive_problems`). A refused mission is not dived.
- mission: the dives and surface legs; a resumed mission comes back here directly.
- end_of_mission: back at the surface; the next mission, a sleep or idle.
- sleep: the power board cuts the power until a wake-up time (the daemon stops).
- recovery: the daemon stops at the surface for good (its run is over, or it cannot
  dive: the cause says why).

Nothing here does I/O or reads a clock: `seabotd.daemon.run_missions` feeds it the facts
(what preflight found, how each run ended, what waits in the mission desk) and does
what the phase says.
"""

from __future__ import annotations

import math
from dataclasses import replace
from enum import StrEnum

from seabotd.immutable import immutable


class Phase(StrEnum):
    BOOT = "boot"
    SELF_TEST = "self_test"
    IDLE = "idle"
    PRE_DIVE = "pre_dive"
    MISSION = "mission"
    END_OF_MISSION = "end_of_mission"
    SLEEP = "sleep"
    RECOVERY = "recovery"


class Ending(StrEnum):
    """How a run (a mission, or an idle period) ended, as the edge reads its result."""

    DONE = "done"
    """As planned, recalled by the operator, or replaced by a new one at the surface."""
    REFUSED = "refused"
    """Its pre-dive checks failed: it never dived."""
    FAILED = "failed"
    """An emergency, a safety abort, or stops never reached."""
    DEVICES = "devices"
    """A required device did not answer (preflight): the float cannot dive."""


FINAL = frozenset({Phase.SLEEP, Phase.RECOVERY})
"""The phases the daemon stops in."""


@immutable
class Life:
    """Where the float is in its life. `cause` says why it came to this phase."""

    phase: Phase = Phase.BOOT
    serve: bool = False
    """Stay alive at the surface between missions (`--serve`, the float's service)."""
    cause: str = ""

    def _to(self, phase: Phase, cause: str = "") -> Life:
        return replace(self, phase=phase, cause=cause)

    def booted(self) -> Life:
        self._expect(Phase.BOOT)
        return self._to(Phase.SELF_TEST)

    def self_tested(self, problem: str | None, *, resuming: bool, mission: bool) -> Life:
        """After the self-test: a resumed mission goes on at once (the float may be under
        water: it was checked before its first dive); a new one goes to its pre-dive."""
        self._expect(Phase.SELF_TEST)
        if problem is not None:
            return self._to(Phase.RECOVERY, problem)
        if resuming:
            return self._to(Phase.MISSION, "resumed after a restart")
        return self._next(mission, "")

    def pre_dived(self) -> Life:
        """The mission is handed to the mission task, whose first steps at the surface are
        the pre-dive checks (they need live readings)."""
        self._expect(Phase.PRE_DIVE)
        return self._to(Phase.MISSION)

    def ran(self, ending: Ending, cause: str = "", *, idle: bool) -> Life:
        """A run is over: a mission (phase mission) or an idle period (phase idle)."""
        self._expect(Phase.IDLE if idle else Phase.MISSION)
        if ending is Ending.DEVICES:
            return self._to(Phase.RECOVERY, cause)
        if ending is Ending.DONE:
            return self._to(Phase.END_OF_MISSION, cause) if not idle else self
        # Refused or failed: the float is at the surface (or going there); serving, it
        # idles, an emergency latched (then no mission replaces it until it is cleared).
        if self.serve:
            return self._to(Phase.IDLE, cause)
        return self._to(Phase.RECOVERY, cause)

    def asleep(self, accepted: bool, until: str, problem: str = "") -> Life:
        """A sleep was asked at a safe point: asleep when the power board took it; else
        the life goes on where it was."""
        if self.phase in FINAL:
            raise ValueError(f"sleep asked in phase {self.phase}")
        if accepted:
            return self._to(Phase.SLEEP, f"asleep until {until}")
        return replace(self, cause=f"sleep until {until} refused: {problem}")

    def woke(self) -> Life:
        """The power board powered the float again at its wake-up time: a new boot (on
        the float a new process; the simulation goes on in the same one)."""
        self._expect(Phase.SLEEP)
        return self._to(Phase.SELF_TEST, "woke up")

    def next(self, mission_waiting: bool) -> Life:
        """After the end of a mission, or an idle period that ran out or was replaced."""
        if self.phase not in (Phase.END_OF_MISSION, Phase.IDLE):
            raise ValueError(f"no next run from phase {self.phase}")
        return self._next(mission_waiting, self.cause)

    def _next(self, mission_waiting: bool, cause: str) -> Life:
        if mission_waiting:
            return self._to(Phase.PRE_DIVE)
        if self.serve:
            return self._to(Phase.IDLE)
        return self._to(Phase.RECOVERY, cause or "no mission left")

    def _expect(self, phase: Phase) -> None:
        if self.phase is not phase:
            raise ValueError(f"expected phase {phase}, the float is in {self.phase}")


@immutable
class PreDiveFacts:
    """What the float knows at the surface before its first dive; None: not known yet."""

    clock_synchronised: bool
    energy_wh: float | None
    """The batteries' remaining energy (the power board)."""
    energy_needed_wh: float
    """What the mission needs, reserve included (the `energy` rule's figure)."""
    humidity_pct: float | None
    internal_pressure_pa: float | None
    emergency: str | None = ""
    """A latched emergency's cause ("" when none, None while safety has not reported)."""


@immutable
class PreDiveLimits:
    max_humidity_pct: float
    max_internal_pressure_pa: float
    disabled: frozenset[str] = frozenset()
    """Safety rules switched off (`[safety] disabled_rules`): their pre-dive checks too
    (`leak_humidity`, `leak_pressure`, `energy`)."""


@immutable
class PreDive:
    """The checks' verdict: `refused` ends the mission before it dives; `waiting` lists
    what is not known yet (the float waits at the surface for it, up to a limit)."""

    refused: tuple[str, ...]
    waiting: tuple[str, ...]

    @property
    def clear(self) -> bool:
        return not self.refused and not self.waiting


def pre_dive_problems(facts: PreDiveFacts, limits: PreDiveLimits) -> PreDive:
    """What stands against the first dive: refusals (an emergency latched, too little
    energy, a wet hull) and facts not known yet (safety's first report, UTC, the first
    battery and hull readings). A check whose safety rule is switched off is skipped."""
    refused: list[str] = []
    waiting: list[str] = []
    if facts.emergency is None:
        waiting.append("safety has not reported yet")
    elif facts.emergency:
        refused.append(f"an emergency is latched ({facts.emergency})")
    if not facts.clock_synchronised:
        waiting.append("the clock has not learnt UTC from GNSS")
    off = limits.disabled
    energy = facts.energy_wh
    if "energy" not in off:
        if energy is None or not math.isfinite(energy):
            waiting.append("no battery reading")
        elif energy < facts.energy_needed_wh:
            refused.append(
                f"the batteries hold {energy:.0f} Wh, the mission needs "
                f"{facts.energy_needed_wh:.0f} Wh"
            )
    humidity, pressure = "leak_humidity" not in off, "leak_pressure" not in off
    if (humidity or pressure) and (
        facts.humidity_pct is None or facts.internal_pressure_pa is None
    ):
        waiting.append("no reading of the hull's inside")
    elif facts.humidity_pct is not None and facts.internal_pressure_pa is not None:
        if humidity and facts.humidity_pct > limits.max_humidity_pct:
            refused.append(
                f"leak: humidity {facts.humidity_pct:.0f} % inside the hull "
                f"(limit {limits.max_humidity_pct:g} %)"
            )
        if pressure and facts.internal_pressure_pa > limits.max_internal_pressure_pa:
            refused.append(
                f"leak: {facts.internal_pressure_pa / 100:.0f} mbar inside the hull "
                f"(limit {limits.max_internal_pressure_pa / 100:g} mbar)"
            )
    return PreDive(tuple(refused), tuple(waiting))

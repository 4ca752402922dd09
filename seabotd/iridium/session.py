"""One SBD session at the surface, as a pure state machine: no I/O, no clock.

`SbdSession` is told the time and the outcome of each step and answers the next step:

    session = SbdSession(mo, budget_s, start_s=now)
    while not isinstance(action := session.next_action(now), Finish):
        result = <do action>            # seabotd.iridium.link does it with the driver
        if <a ring alert arrived>:
            session.note_ring()
        session.feed(result, now)
    record = session.record()

The steps: power on (and wait for the modem's `AT`) → wait for signal (`AT+CSQ` every
`signal_poll_s` until `min_signal` bars, for at most `signal_wait_s`; then try anyway) →
write the MO (`AT+SBDWB`) → `AT+SBDIX`; after a session that got an MT read it
(`AT+SBDRB`, first: a power cycle would lose it) and after the MO got through clear the
MO buffer (`AT+SBDD0`, or the next SBDIX would send it again) → SBDIX again while the
gateway has MT messages queued or a ring alert is unanswered (then `AT+SBDIXA`) → power
off. A failed SBDIX (no service, 32, or any failure code) is retried after a backoff
that doubles from `backoff_initial_s` to `backoff_max_s` and is reset by a success. A
modem that does not answer is power-cycled, at most `max_power_cycles` times; its MO
buffer is then written again.

The budget: no step starts once `budget_s` is spent, an SBDIX is not started with less
than `sbdix_min_s` left, and each step's timeout is cut to what is left, so the session
ends within the budget, plus at most one `AT+SBDRB` (`command_timeout_s`) to save an MT
the gateway already handed over (and, with the driver, up to 1 s of the modem's init
after a power-up that ended at the deadline), plus the power-off. Whatever happens the
last step before `Finish` is `PowerOff`.
"""

from __future__ import annotations

from dataclasses import field
from enum import StrEnum

from seabotd.immutable import immutable
from seabotd.iridium.at import MO_MAX_BYTES, SbdixResult

# -- the steps (actions) ---------------------------------------------------------------


@immutable
class PowerOn:
    """Switch the modem on, wait until it answers `AT` (at most `boot_timeout_s`), init."""

    boot_timeout_s: float


@immutable
class PowerCycle:
    """Switch the modem off for `off_s`, then as `PowerOn`."""

    off_s: float
    boot_timeout_s: float


@immutable
class CheckSignal:
    """`AT+CSQ`."""

    timeout_s: float


@immutable
class Wait:
    """Do nothing until `until_s`."""

    until_s: float


@immutable
class WriteMo:
    """`AT+SBDWB`."""

    payload: bytes
    timeout_s: float


@immutable
class Initiate:
    """`AT+SBDIX`, or `AT+SBDIXA` with `answer_ring`."""

    answer_ring: bool
    timeout_s: float


@immutable
class ClearMo:
    """`AT+SBDD0`."""

    timeout_s: float


@immutable
class ReadMt:
    """`AT+SBDRB`, expecting `expected_length` bytes."""

    expected_length: int
    timeout_s: float


@immutable
class PowerOff:
    """Switch the modem off."""


class SessionEnd(StrEnum):
    COMPLETE = "complete"
    """The MO got through (or there was none) and no MT is left at the gateway."""
    BUDGET = "budget"
    """The time budget ran out first."""
    MODEM_SILENT = "modem_silent"
    """The modem stopped answering and power cycles did not bring it back."""
    MO_REFUSED = "mo_refused"
    """The modem would not take the MO message (`AT+SBDWB`), or it is too long."""
    ATTEMPTS = "attempts"
    """`max_sessions` SBDIX were made."""


@immutable
class Finish:
    """The session is over (the modem is off): `SbdSession.record()` tells how."""

    end: SessionEnd


Action = (
    PowerOn | PowerCycle | CheckSignal | Wait | WriteMo | Initiate | ClearMo | ReadMt | PowerOff
)
"""A step to do, and then `feed` its result."""

# -- the results -----------------------------------------------------------------------


@immutable
class Done:
    """The step succeeded with nothing to report (powered, waited, written, cleared)."""


@immutable
class NoAnswer:
    """The modem did not answer within the step's timeout."""

    detail: str


@immutable
class Failed:
    """The modem answered ERROR or nonsense, or the port or line failed."""

    detail: str


@immutable
class Signal:
    bars: int


@immutable
class MoRefused:
    """`AT+SBDWB` result `code` (1 timeout, 2 checksum, 3 size)."""

    code: int
    detail: str


@immutable
class Sbdix:
    result: SbdixResult


@immutable
class MtPayload:
    payload: bytes


@immutable
class MtCorrupt:
    detail: str


Result = Done | NoAnswer | Failed | Signal | MoRefused | Sbdix | MtPayload | MtCorrupt

_EXPECTED: dict[type[Action], tuple[type[Result], ...]] = {
    PowerOn: (Done,),
    PowerCycle: (Done,),
    CheckSignal: (Signal,),
    Wait: (Done,),
    WriteMo: (Done, MoRefused),
    Initiate: (Sbdix,),
    ClearMo: (Done,),
    ReadMt: (MtPayload, MtCorrupt),
    PowerOff: (Done,),
}


@immutable
class SessionSettings:
    min_signal: int = 2
    """Bars (`AT+CSQ`, 0-5) to wait for before the first SBDIX."""
    signal_wait_s: float = 60.0
    """After this long without `min_signal`, try SBDIX anyway."""
    signal_poll_s: float = 5.0
    backoff_initial_s: float = 5.0
    backoff_max_s: float = 60.0
    command_timeout_s: float = 5.0
    sbdix_timeout_s: float = 90.0
    sbdix_min_s: float = 10.0
    """An SBDIX is not started with less of the budget left."""
    boot_timeout_s: float = 10.0
    power_off_s: float = 2.5
    max_power_cycles: int = 2
    max_mo_writes: int = 3
    max_mt_reads: int = 2
    """Reads of one MT before it is given up as corrupted."""
    max_clears: int = 2
    max_sessions: int = 30
    """SBDIX attempts in one session at most."""

    def __post_init__(self) -> None:
        if not 0 <= self.min_signal <= 5:
            raise ValueError("min_signal must be 0-5")
        for name in (
            "signal_poll_s",
            "backoff_initial_s",
            "command_timeout_s",
            "sbdix_timeout_s",
            "boot_timeout_s",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0")
        for name in ("signal_wait_s", "sbdix_min_s", "power_off_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0")
        if not self.backoff_max_s >= self.backoff_initial_s:
            raise ValueError("backoff_max_s must be >= backoff_initial_s")
        for name in ("max_power_cycles",):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0")
        for name in ("max_mo_writes", "max_mt_reads", "max_clears", "max_sessions"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1")


@immutable
class SbdixAttempt:
    """One SBDIX: when it ended, whether it answered a ring, its codes (None: the modem
    did not answer, or answered nonsense: `detail`)."""

    time_s: float
    answered_ring: bool
    result: SbdixResult | None
    detail: str = ""


@immutable
class SessionRecord:
    """What one session did."""

    mo: bytes
    """The MO message it was given (b'': a mailbox check)."""
    mo_sent: bool
    """The gateway acknowledged the MO (an SBDIX with MO status 0-4 after it was written)."""
    momsn: int | None
    """The MOMSN the MO got through with."""
    attempts: tuple[SbdixAttempt, ...]
    signal: tuple[int, ...]
    """Every `AT+CSQ` reading, in order."""
    mt: tuple[bytes, ...]
    """The MT payloads received, in order (undecoded)."""
    mt_corrupted: int
    """`AT+SBDRB` reads that gave a corrupted frame."""
    mt_lost: int
    """MT messages the gateway handed over that could not be read (corrupted every
    time, or lost in a power cycle)."""
    power_cycles: int
    started_s: float
    ended_s: float
    end: SessionEnd
    detail: str
    """Why the session ended, in words."""
    errors: tuple[str, ...] = field(default=())
    """The modem's troubles met on the way, in order."""

    @property
    def duration_s(self) -> float:
        return self.ended_s - self.started_s


class SbdSession:
    """The state machine of one session (see the module's docstring). `next_action(now)`
    and `feed(result, now)` alternate; `note_ring()` may be called at any time."""

    def __init__(
        self,
        mo: bytes,
        budget_s: float,
        start_s: float,
        settings: SessionSettings | None = None,
    ) -> None:
        self.settings = settings if settings is not None else SessionSettings()
        self._mo = bytes(mo)
        self._start_s = start_s
        self._deadline_s = start_s + max(0.0, budget_s)
        self._budget_s = max(0.0, budget_s)
        self._pending: Action | None = None
        # the modem
        self._powered_up = 0  # PowerOn/PowerCycle steps issued
        self._power_cycles = 0
        self._ready = False
        self._powered_off = False
        # signal
        self._signal_done = False
        self._signal_deadline_s: float | None = None
        self._next_csq_s = start_s
        self._signals: list[int] = []
        # MO
        self._mo_written = False
        self._mo_writes = 0
        self._mo_sent = False
        self._mo_cleared = False
        self._clears = 0
        self._momsn: int | None = None
        # SBDIX
        self._attempts: list[SbdixAttempt] = []
        self._any_success = False
        self._next_attempt_s = start_s
        self._backoff_s = self.settings.backoff_initial_s
        self._ring = False
        self._mt_queued = 0
        # MT
        self._mt_to_read: int | None = None
        self._mt_reads = 0
        self._mts: list[bytes] = []
        self._mt_corrupted = 0
        self._mt_lost = 0
        # the end
        self._errors: list[str] = []
        self._end: SessionEnd | None = None
        self._detail = ""
        self._ended_s: float | None = None

    # -- queries ------------------------------------------------------------------------

    @property
    def deadline_s(self) -> float:
        return self._deadline_s

    @property
    def finished(self) -> bool:
        return self._ended_s is not None

    @property
    def ring_pending(self) -> bool:
        return self._ring

    @property
    def next_attempt_s(self) -> float:
        """When the next SBDIX may start (the backoff)."""
        return self._next_attempt_s

    def record(self) -> SessionRecord:
        """The record; only once `next_action` returned `Finish`."""
        if self._ended_s is None or self._end is None:
            raise RuntimeError("the session is not finished")
        return SessionRecord(
            mo=self._mo,
            mo_sent=self._mo_sent,
            momsn=self._momsn,
            attempts=tuple(self._attempts),
            signal=tuple(self._signals),
            mt=tuple(self._mts),
            mt_corrupted=self._mt_corrupted,
            mt_lost=self._mt_lost,
            power_cycles=self._power_cycles,
            started_s=self._start_s,
            ended_s=self._ended_s,
            end=self._end,
            detail=self._detail,
            errors=tuple(self._errors),
        )

    # -- inputs -------------------------------------------------------------------------

    def note_ring(self) -> None:
        """A ring alert arrived: the gateway has an MT; the next SBDIX answers it."""
        self._ring = True

    def next_action(self, now_s: float) -> Action | Finish:
        """The next step at `now_s`; `Finish` (again and again) once the session is over."""
        if self._pending is not None:
            raise RuntimeError(f"feed the result of {self._pending!r} first")
        if self._ended_s is not None:
            assert self._end is not None
            return Finish(self._end)
        if self._end is None:
            action = self._decide(now_s)
            if action is not None:
                return self._issue(action)
        if not self._powered_off:
            return self._issue(PowerOff())
        self._ended_s = now_s
        assert self._end is not None
        return Finish(self._end)

    def feed(self, result: Result, now_s: float) -> None:
        """The result of the step `next_action` gave last."""
        action = self._pending
        if action is None:
            raise RuntimeError("no step is waiting for a result")
        self._pending = None
        if isinstance(result, NoAnswer | Failed):
            self._errors.append(result.detail)
            self._trouble(action, result, now_s)
            return
        if not isinstance(result, _EXPECTED[type(action)]):
            raise RuntimeError(f"{result!r} is not a result of {action!r}")
        match action:
            case PowerOn() | PowerCycle():
                self._ready = True
                if self._signal_deadline_s is None:
                    self._signal_deadline_s = now_s + self.settings.signal_wait_s
            case CheckSignal():
                assert isinstance(result, Signal)
                self._signals.append(result.bars)
                self._signal_polled(now_s, result.bars)
            case WriteMo():
                if isinstance(result, MoRefused):
                    self._errors.append(result.detail)
                    self._mo_writes += 1
                    if result.code == 3:
                        self._stop(
                            SessionEnd.MO_REFUSED, f"the modem refused the MO: {result.detail}"
                        )
                else:
                    self._mo_written = True
            case Initiate():
                assert isinstance(result, Sbdix)
                self._sbdix(action, result.result, now_s)
            case ClearMo():
                self._mo_cleared = True
            case ReadMt():
                if isinstance(result, MtPayload):
                    self._mts.append(result.payload)
                    self._mt_to_read = None
                else:
                    assert isinstance(result, MtCorrupt)
                    self._errors.append(result.detail)
                    self._mt_corrupted += 1
                    self._mt_read_failed()
            case PowerOff():
                self._powered_off = True
            case Wait():
                pass

    # -- the machine --------------------------------------------------------------------

    def _issue(self, action: Action) -> Action:
        self._pending = action
        if isinstance(action, PowerOn | PowerCycle):
            self._powered_up += 1
            self._ready = False
            self._powered_off = False
            self._modem_reset()
            if isinstance(action, PowerCycle):
                self._power_cycles += 1
        elif isinstance(action, PowerOff):
            self._ready = False
        return action

    def _modem_reset(self) -> None:
        """The modem is (about to be) switched off: its MO and MT buffers are lost."""
        self._mo_written = False
        if self._mo_sent:
            self._mo_cleared = True  # nothing left to send twice
        if self._mt_to_read is not None:
            self._mt_to_read = None
            self._mt_lost += 1

    def _stop(self, end: SessionEnd, detail: str) -> None:
        if self._end is None:
            self._end = end
            self._detail = detail

    def _decide(self, now: float) -> Action | None:
        s = self.settings
        left = self._deadline_s - now
        if len(self._mo) > MO_MAX_BYTES:
            self._stop(
                SessionEnd.MO_REFUSED, f"the MO is {len(self._mo)} bytes, more than {MO_MAX_BYTES}"
            )
            return None
        if self._ready and self._mt_to_read is not None:
            # Even past the deadline: the gateway already handed this MT over.
            return ReadMt(self._mt_to_read, s.command_timeout_s)
        if left <= 0:
            self._stop(SessionEnd.BUDGET, f"the budget of {self._budget_s:g} s is spent")
            return None
        if not self._ready:
            if self._powered_up == 0:
                return PowerOn(min(s.boot_timeout_s, left))
            if self._power_cycles >= s.max_power_cycles:
                last = self._errors[-1] if self._errors else "no answer"
                self._stop(
                    SessionEnd.MODEM_SILENT,
                    f"the modem does not answer after {self._power_cycles} power cycles ({last})",
                )
                return None
            if left <= s.power_off_s:
                self._stop(SessionEnd.BUDGET, "the budget is spent (no time to power-cycle)")
                return None
            return PowerCycle(s.power_off_s, min(s.boot_timeout_s, left - s.power_off_s))
        if not self._signal_done:
            if now < self._next_csq_s:
                return Wait(min(self._next_csq_s, self._deadline_s))
            return CheckSignal(min(s.command_timeout_s, left))
        if self._mo and not self._mo_sent and not self._mo_written:
            if self._mo_writes >= s.max_mo_writes:
                self._stop(
                    SessionEnd.MO_REFUSED,
                    f"the modem did not take the MO in {self._mo_writes} tries",
                )
                return None
            return WriteMo(self._mo, min(s.command_timeout_s, left))
        if self._mo_sent and not self._mo_cleared:
            return ClearMo(min(s.command_timeout_s, left))
        wanted = (not self._mo_sent) if self._mo else (not self._any_success)
        if not (wanted or self._mt_queued > 0 or self._ring):
            self._stop(SessionEnd.COMPLETE, self._complete_detail())
            return None
        if len(self._attempts) >= s.max_sessions:
            self._stop(SessionEnd.ATTEMPTS, f"{len(self._attempts)} SBDIX made")
            return None
        if self._next_attempt_s > self._deadline_s - s.sbdix_min_s or left < s.sbdix_min_s:
            self._stop(
                SessionEnd.BUDGET,
                f"the budget of {self._budget_s:g} s leaves no time for another SBDIX",
            )
            return None
        if now < self._next_attempt_s:
            return Wait(self._next_attempt_s)
        return Initiate(self._ring, min(s.sbdix_timeout_s, left))

    def _complete_detail(self) -> str:
        parts = []
        if self._mo:
            parts.append(f"MO sent (MOMSN {self._momsn})")
        else:
            parts.append("mailbox checked")
        parts.append(f"{len(self._mts)} MT received")
        return ", ".join(parts)

    def _signal_polled(self, now: float, bars: int | None) -> None:
        s = self.settings
        deadline = self._signal_deadline_s if self._signal_deadline_s is not None else now
        if bars is not None and bars >= s.min_signal:
            self._signal_done = True
        elif now + s.signal_poll_s > deadline:
            self._signal_done = True  # waited long enough: the SBDIX will tell
        else:
            self._next_csq_s = now + s.signal_poll_s

    def _sbdix(self, action: Initiate, result: SbdixResult, now: float) -> None:
        self._attempts.append(SbdixAttempt(now, action.answer_ring, result))
        if not result.mo_ok:
            self._failed_attempt(now)
            return
        self._any_success = True
        self._backoff_s = self.settings.backoff_initial_s
        self._next_attempt_s = now
        if action.answer_ring:
            self._ring = False
        if self._mo and self._mo_written and not self._mo_sent:
            self._mo_sent = True
            self._momsn = result.momsn
            self._mo_cleared = False
        if result.mt_received:
            self._mt_to_read = result.mt_length
            self._mt_reads = 0
        self._mt_queued = result.mt_queued

    def _failed_attempt(self, now: float) -> None:
        self._next_attempt_s = now + self._backoff_s
        self._backoff_s = min(2 * self._backoff_s, self.settings.backoff_max_s)

    def _mt_read_failed(self) -> None:
        self._mt_reads += 1
        if self._mt_reads >= self.settings.max_mt_reads:
            self._mt_to_read = None
            self._mt_lost += 1

    def _trouble(self, action: Action, result: NoAnswer | Failed, now: float) -> None:
        """The step failed: the modem did not answer (`NoAnswer`: it is power-cycled
        next), or answered wrong (`Failed`)."""
        if isinstance(action, Initiate):
            self._attempts.append(SbdixAttempt(now, action.answer_ring, None, result.detail))
        if isinstance(action, PowerOff):
            self._powered_off = True  # the line was driven (or cannot be): nothing more to do
            return
        if isinstance(action, Wait):
            return
        if isinstance(result, NoAnswer) or isinstance(action, PowerOn | PowerCycle):
            self._ready = False  # hung: power-cycled next (no backoff: not the sky's fault)
            return
        match action:
            case CheckSignal():
                self._signal_polled(now, None)
            case WriteMo():
                self._mo_writes += 1
            case Initiate():
                self._failed_attempt(now)
            case ClearMo():
                self._clears += 1
                if self._clears >= self.settings.max_clears:
                    self._mo_cleared = True  # go on; the MO may be sent twice
            case ReadMt():
                self._mt_read_failed()

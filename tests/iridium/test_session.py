"""The SBD session state machine, pure: a scripted modem answers each step and the test
keeps the clock."""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import pytest

from seabotd.iridium.at import SbdixResult
from seabotd.iridium.session import (
    Action,
    CheckSignal,
    ClearMo,
    Done,
    Failed,
    Finish,
    Initiate,
    MoRefused,
    MtCorrupt,
    MtPayload,
    NoAnswer,
    PowerCycle,
    PowerOff,
    PowerOn,
    ReadMt,
    Result,
    Sbdix,
    SbdSession,
    SessionEnd,
    SessionRecord,
    SessionSettings,
    Signal,
    Wait,
    WriteMo,
)

A = TypeVar("A")
OK = SbdixResult(0, 1, 0, 0, 0, 0)
NO_SERVICE = SbdixResult(32, 1, 2, 0, 0, 0)


def mt(length: int, queued: int, mtmsn: int = 1) -> SbdixResult:
    return SbdixResult(0, 1, 1, mtmsn, length, queued)


@dataclass
class Script:
    """A modem for the state machine: what each kind of step answers, and how long it
    takes. Lists are consumed in order (their last item repeats)."""

    power: list[Result] = field(default_factory=lambda: [Done()])
    csq: list[Result] = field(default_factory=lambda: [Signal(5)])
    write: list[Result] = field(default_factory=lambda: [Done()])
    sbdix: list[Result] = field(default_factory=lambda: [Sbdix(OK)])
    clear: list[Result] = field(default_factory=lambda: [Done()])
    read: list[Result] = field(default_factory=lambda: [MtPayload(b"mt")])
    sbdix_s: float = 10.0
    command_s: float = 0.5
    boot_s: float = 1.0
    rings_after: set[int] = field(default_factory=set)
    """Ring alerts noted after these steps (0-based step numbers)."""

    def answer(self, action: Action, now: float) -> tuple[Result, float]:
        def take(results: list[Result]) -> Result:
            return results.pop(0) if len(results) > 1 else results[0]

        match action:
            case PowerOn():
                return take(self.power), self.boot_s
            case PowerCycle():
                return take(self.power), action.off_s + self.boot_s
            case CheckSignal():
                return take(self.csq), self.command_s
            case Wait():
                return Done(), max(0.0, action.until_s - now)
            case WriteMo():
                return take(self.write), self.command_s
            case Initiate():
                result = take(self.sbdix)
                return result, (action.timeout_s if isinstance(result, NoAnswer) else self.sbdix_s)
            case ClearMo():
                return take(self.clear), self.command_s
            case ReadMt():
                return take(self.read), self.command_s
            case PowerOff():
                return Done(), 0.0


@dataclass
class Run:
    steps: list[tuple[float, Action]]
    """(start time, step)."""
    finish: Finish
    record: SessionRecord

    def kinds(self) -> list[str]:
        return [type(a).__name__ for _, a in self.steps]

    def of(self, kind: type[A]) -> list[tuple[float, A]]:
        return [(t, a) for t, a in self.steps if isinstance(a, kind)]


def drive(
    session: SbdSession,
    script: Script,
    now: float = 0.0,
    max_steps: int = 2000,
    answer: Callable[[Action, float], tuple[Result, float]] | None = None,
) -> Run:
    steps: list[tuple[float, Action]] = []
    respond = script.answer if answer is None else answer
    for n in range(max_steps):
        action = session.next_action(now)
        if isinstance(action, Finish):
            assert session.next_action(now + 100) == action  # idempotent
            return Run(steps, action, session.record())
        steps.append((now, action))
        result, took = respond(action, now)
        now += took
        if n in script.rings_after:
            session.note_ring()
        session.feed(result, now)
    raise AssertionError(f"no Finish in {max_steps} steps: {steps[-5:]}")


def test_a_clean_session() -> None:
    run = drive(SbdSession(b"telemetry", 300, 0.0), Script())
    assert run.kinds() == [
        "PowerOn", "CheckSignal", "WriteMo", "Initiate", "ClearMo", "PowerOff"
    ]  # fmt: skip
    assert run.of(WriteMo)[0][1] == WriteMo(b"telemetry", 0.5 * 10)
    assert run.of(Initiate)[0][1] == Initiate(False, 90.0)
    r = run.record
    assert run.finish == Finish(SessionEnd.COMPLETE) and r.end is SessionEnd.COMPLETE
    assert r.mo == b"telemetry" and r.mo_sent and r.momsn == 1
    assert r.signal == (5,) and r.mt == () and r.power_cycles == 0
    assert [a.result for a in r.attempts] == [OK]
    assert r.started_s == 0.0 and r.duration_s == pytest.approx(1 + 0.5 + 0.5 + 10 + 0.5)


def test_backoff_doubles_from_5_to_60_s_and_a_success_resets_it() -> None:
    settings = SessionSettings(backoff_initial_s=5, backoff_max_s=60)
    failure: Result = Sbdix(NO_SERVICE)
    sbdix: list[Result] = [failure] * 7 + [Sbdix(mt(3, 1))] + [failure] * 2
    script = Script(sbdix=[*sbdix, Sbdix(OK)])
    run = drive(SbdSession(b"m", 3600, 0.0, settings), script)
    initiates = [t for t, _ in run.of(Initiate)]
    ends = [a.time_s for a in run.record.attempts]
    gaps = [round(start - end, 6) for end, start in zip(ends, initiates[1:], strict=False)]
    # after the 7 failures: 5, 10, 20, 40, 60, 60, 60; after the success, the MT read
    # (0.5 s) then at once; after the next failure, 5 again, then 10
    assert gaps[:7] == [5, 10, 20, 40, 60, 60, 60]
    assert gaps[7] == pytest.approx(0.5 + 0.5)  # ReadMt, ClearMo
    assert gaps[8:] == [5, 10]
    assert run.record.end is SessionEnd.COMPLETE and run.record.mo_sent


def test_the_budget_is_respected_without_service() -> None:
    settings = SessionSettings(sbdix_min_s=10)
    budget = 200.0
    session = SbdSession(b"m", budget, 1000.0, settings)
    run = drive(session, Script(sbdix=[Sbdix(NO_SERVICE)]), now=1000.0)
    r = run.record
    assert r.end is SessionEnd.BUDGET and not r.mo_sent and r.momsn is None
    deadline = 1000 + budget
    for t, action in run.steps:
        if not isinstance(action, PowerOff):
            assert t < deadline
        if isinstance(action, Initiate):
            assert t <= deadline - 10 and action.timeout_s <= deadline - t
    assert r.ended_s <= deadline
    assert run.kinds()[-1] == "PowerOff"
    # power on 1 s, CSQ and SBDWB 0.5 s each: the first SBDIX at 1002, 10 s long; then
    # after 5, 10, 20, 40, 60 s; the next one, at 1257, would be past 1200 - 10
    assert [t for t, _ in run.of(Initiate)] == [1002, 1017, 1037, 1067, 1117, 1187]
    assert len(r.attempts) == 6 and all(a.result == NO_SERVICE for a in r.attempts)
    assert r.ended_s == 1197


def test_sbdix_timeout_is_cut_to_the_budget_left() -> None:
    run = drive(SbdSession(b"m", 60.0, 0.0), Script(sbdix=[NoAnswer("AT+SBDIX: no answer")]))
    (t, first), *_ = run.of(Initiate)
    assert first.timeout_s == pytest.approx(60 - t)
    assert run.record.end is SessionEnd.BUDGET and run.record.ended_s == pytest.approx(60)
    assert run.kinds()[-1] == "PowerOff"


def test_queued_mts_are_fetched_in_a_loop_and_read_before_the_mo_is_cleared() -> None:
    script = Script(
        sbdix=[Sbdix(mt(3, 2, 7)), Sbdix(mt(4, 1, 8)), Sbdix(mt(5, 0, 9))],
        read=[MtPayload(b"one"), MtPayload(b"two2"), MtPayload(b"three")],
    )
    run = drive(SbdSession(b"m", 600, 0.0), script)
    got = [a for _, a in run.of(ReadMt)]
    assert run.kinds()[3:] == [
        "Initiate", "ReadMt", "ClearMo", "Initiate", "ReadMt", "Initiate", "ReadMt", "PowerOff"
    ]  # fmt: skip
    assert [a.expected_length for a in got] == [3, 4, 5]
    assert run.record.mt == (b"one", b"two2", b"three")
    assert run.record.end is SessionEnd.COMPLETE


def test_a_ring_is_answered_with_sbdixa() -> None:
    # a ring noted after the signal check: the first SBDIX answers it
    run = drive(SbdSession(b"m", 600, 0.0), Script(rings_after={1}))
    assert [a.answer_ring for _, a in run.of(Initiate)] == [True]
    assert run.record.attempts[0].answered_ring
    # a ring during the SBDIX that sent the MO: one more session, as SBDIXA
    script = Script(rings_after={3}, sbdix=[Sbdix(OK), Sbdix(mt(2, 0))])
    run = drive(SbdSession(b"m", 600, 0.0), script)
    assert [a.answer_ring for _, a in run.of(Initiate)] == [False, True]
    assert run.record.mt == (b"mt",)
    # an SBDIXA that fails leaves the ring unanswered: the retry answers it again
    script = Script(rings_after={1}, sbdix=[Sbdix(NO_SERVICE), Sbdix(OK)])
    run = drive(SbdSession(b"m", 600, 0.0), script)
    assert [a.answer_ring for _, a in run.of(Initiate)] == [True, True]


def test_a_mailbox_check_without_mo() -> None:
    run = drive(SbdSession(b"", 600, 0.0), Script(sbdix=[Sbdix(NO_SERVICE), Sbdix(mt(2, 0))]))
    assert "WriteMo" not in run.kinds() and "ClearMo" not in run.kinds()
    assert len(run.of(Initiate)) == 2 and run.record.mt == (b"mt",)
    assert run.record.end is SessionEnd.COMPLETE and not run.record.mo_sent


def test_a_modem_that_stops_answering_is_power_cycled_and_the_mo_written_again() -> None:
    script = Script(sbdix=[NoAnswer("AT+SBDIX: no answer within 90 s"), Sbdix(OK)])
    run = drive(SbdSession(b"m", 600, 0.0), script)
    assert run.kinds() == [
        "PowerOn", "CheckSignal", "WriteMo", "Initiate",
        "PowerCycle", "WriteMo", "Initiate", "ClearMo", "PowerOff",
    ]  # fmt: skip
    assert run.of(PowerCycle)[0][1] == PowerCycle(2.5, 10.0)
    r = run.record
    assert r.power_cycles == 1 and r.mo_sent and r.end is SessionEnd.COMPLETE
    assert r.attempts[0].result is None and "no answer" in r.attempts[0].detail
    assert r.errors == ("AT+SBDIX: no answer within 90 s",)


def test_a_dead_modem_ends_the_session_after_bounded_power_cycles() -> None:
    settings = SessionSettings(max_power_cycles=3)
    script = Script(power=[NoAnswer("AT (boot): no answer within 10 s")])
    run = drive(SbdSession(b"m", 3600, 0.0, settings), script)
    assert run.kinds() == ["PowerOn", "PowerCycle", "PowerCycle", "PowerCycle", "PowerOff"]
    r = run.record
    assert r.end is SessionEnd.MODEM_SILENT and r.power_cycles == 3 and not r.mo_sent
    assert "after 3 power cycles" in r.detail and "AT (boot)" in r.detail
    assert r.duration_s < 60


def test_the_signal_is_polled_then_given_up_on() -> None:
    settings = SessionSettings(min_signal=2, signal_poll_s=5, signal_wait_s=30)
    script = Script(csq=[Signal(0), Signal(1), Signal(3)])
    run = drive(SbdSession(b"m", 600, 0.0, settings), script)
    checks = [t for t, _ in run.of(CheckSignal)]
    assert checks == [1.0, 6.5, 12.0] and run.record.signal == (0, 1, 3)
    # never enough: polled for signal_wait_s, then the SBDIX is tried anyway
    run = drive(SbdSession(b"m", 600, 0.0, settings), Script(csq=[Signal(0)]))
    checks = [t for t, _ in run.of(CheckSignal)]
    assert checks[-1] <= 1.0 + 30 and len(checks) == 6
    assert run.of(Initiate) and run.record.mo_sent
    # a CSQ that fails counts as no signal
    run = drive(SbdSession(b"m", 600, 0.0, settings), Script(csq=[Failed("ERROR"), Signal(5)]))
    assert run.record.signal == (5,) and len(run.of(CheckSignal)) == 2


def test_an_mo_the_modem_refuses() -> None:
    run = drive(SbdSession(b"m", 600, 0.0), Script(write=[MoRefused(3, "AT+SBDWB: result 3")]))
    assert run.record.end is SessionEnd.MO_REFUSED and not run.of(Initiate)
    assert run.kinds()[-1] == "PowerOff"
    settings = SessionSettings(max_mo_writes=3)
    run = drive(SbdSession(b"m", 600, 0.0, settings), Script(write=[MoRefused(2, "bad checksum")]))
    assert len(run.of(WriteMo)) == 3 and run.record.end is SessionEnd.MO_REFUSED
    # a checksum error on the line, then written
    run = drive(SbdSession(b"m", 600, 0.0), Script(write=[MoRefused(2, "x"), Done()]))
    assert len(run.of(WriteMo)) == 2 and run.record.mo_sent


def test_an_mo_too_long_never_powers_the_modem() -> None:
    run = drive(SbdSession(bytes(341), 600, 0.0), Script())
    assert run.kinds() == ["PowerOff"] and run.record.end is SessionEnd.MO_REFUSED


def test_a_corrupted_mt_is_read_again_then_given_up() -> None:
    script = Script(
        sbdix=[Sbdix(mt(3, 1)), Sbdix(mt(4, 0, 2))],
        read=[MtCorrupt("bad checksum"), MtCorrupt("bad checksum"), MtPayload(b"good")],
    )
    run = drive(SbdSession(b"m", 600, 0.0), script)
    r = run.record
    assert len(run.of(ReadMt)) == 3 and r.mt == (b"good",)
    assert r.mt_corrupted == 2 and r.mt_lost == 1 and r.end is SessionEnd.COMPLETE


def test_an_mt_already_downloaded_is_read_even_past_the_deadline() -> None:
    script = Script(sbdix=[Sbdix(mt(9, 3))], sbdix_s=50)
    run = drive(SbdSession(b"m", 40.0, 0.0, SessionSettings(sbdix_min_s=5)), script)
    ((t_read, _),) = run.of(ReadMt)
    assert t_read > 40 and run.record.mt == (b"mt",)
    assert run.kinds()[-2:] == ["ReadMt", "PowerOff"]  # nothing else after the deadline
    assert run.record.end is SessionEnd.BUDGET and run.record.mo_sent


def test_at_most_max_sessions_sbdix() -> None:
    settings = SessionSettings(max_sessions=4, backoff_initial_s=1, backoff_max_s=1)
    run = drive(SbdSession(b"m", 3600, 0.0, settings), Script(sbdix=[Sbdix(NO_SERVICE)]))
    assert len(run.of(Initiate)) == 4 and run.record.end is SessionEnd.ATTEMPTS


def test_a_zero_budget_still_powers_off() -> None:
    run = drive(SbdSession(b"m", 0.0, 5.0), Script(), now=5.0)
    assert run.kinds() == ["PowerOff"] and run.record.end is SessionEnd.BUDGET


def test_misuse_is_a_runtime_error() -> None:
    session = SbdSession(b"m", 100, 0.0)
    with pytest.raises(RuntimeError):
        session.feed(Done(), 0.0)
    assert isinstance(session.next_action(0.0), PowerOn)
    with pytest.raises(RuntimeError):
        session.next_action(0.0)
    with pytest.raises(RuntimeError):
        session.feed(Signal(3), 1.0)  # not what PowerOn gives
    with pytest.raises(RuntimeError):
        SbdSession(b"m", 100, 0.0).record()
    with pytest.raises(ValueError):
        SessionSettings(backoff_initial_s=10, backoff_max_s=5)


def test_any_sequence_of_troubles_ends_powered_off_within_the_budget() -> None:
    for seed in range(300):
        check_random_troubles(seed)


def check_random_troubles(seed: int) -> None:
    rng = random.Random(seed)
    budget = rng.choice([0.0, 15.0, 60.0, 300.0, 900.0])
    settings = SessionSettings(max_power_cycles=rng.randint(0, 3))

    def answer(action: Action, now: float) -> tuple[Result, float]:
        trouble = rng.random() < 0.3
        if isinstance(action, Wait):
            return Done(), max(0.0, action.until_s - now)
        if isinstance(action, PowerOff):
            return Done(), 0.0
        if trouble:
            troubles: list[Result] = [NoAnswer("timeout"), Failed("ERROR")]
            bad = rng.choice(troubles)
            limit = getattr(action, "timeout_s", getattr(action, "boot_timeout_s", 1.0))
            return bad, limit
        match action:
            case CheckSignal():
                return Signal(rng.randint(0, 5)), 0.5
            case WriteMo():
                writes: list[Result] = [Done(), MoRefused(rng.choice([1, 2, 3]), "refused")]
                return rng.choice(writes), 0.5
            case Initiate():
                code = rng.choice([0, 1, 32, 18, 13])
                status = rng.choice([0, 1, 2]) if code in (0, 1) else 2
                r = SbdixResult(code, 1, status, 1, 5 if status == 1 else 0, rng.randint(0, 2))
                return Sbdix(r), min(rng.uniform(3, 40), action.timeout_s)
            case ReadMt():
                reads: list[Result] = [MtPayload(b"x"), MtCorrupt("bad")]
                return rng.choice(reads), 0.5
            case PowerCycle():
                return Done(), action.off_s + 1.0
        return Done(), 0.5

    session = SbdSession(b"m" * rng.randint(1, 340), budget, 50.0, settings)
    run = drive(session, Script(), now=50.0, answer=answer)
    deadline = 50.0 + budget
    assert run.kinds()[-1] == "PowerOff" and run.kinds().count("PowerOff") == 1, seed
    for t, action in run.steps:
        if not isinstance(action, PowerOff | ReadMt):
            assert t < deadline, (seed, t, action)
    # the end: within the budget, plus one MT read past it
    assert run.record.ended_s <= deadline + settings.command_timeout_s
    assert run.record.power_cycles <= settings.max_power_cycles
    assert len(run.record.attempts) <= settings.max_sessions


def test_an_mt_lost_in_a_power_cycle_is_counted_and_not_read_again() -> None:
    script = Script(sbdix=[Sbdix(mt(3, 0))], read=[NoAnswer("AT+SBDRB: no answer within 5 s")])
    run = drive(SbdSession(b"m", 600, 0.0), script)
    assert run.kinds() == [
        "PowerOn", "CheckSignal", "WriteMo", "Initiate", "ReadMt", "PowerCycle", "PowerOff"
    ]  # fmt: skip
    r = run.record
    assert r.mt_lost == 1 and r.mt == () and r.mo_sent and r.end is SessionEnd.COMPLETE

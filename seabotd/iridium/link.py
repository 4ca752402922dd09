"""Run one SBD session (`seabotd.iridium.session.SbdSession`) with the modem driver.

`run_session` does each step the session asks for with `IridiumModem` and its power
line, on the event loop's clock, and turns every modem trouble into a result the session
decides on: it returns a `SessionRecord` and never raises a `DeviceError`. The modem is
off when it returns, and also when it is cancelled.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable

from seabotd.drivers.gpio import GpioLine
from seabotd.drivers.iridium import CorruptMtError, IridiumModem, ModemTimeout, SbdWriteError
from seabotd.errors import DeviceError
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
    SessionRecord,
    SessionSettings,
    Signal,
    Wait,
    WriteMo,
)

_log = logging.getLogger("seabotd.iridium")


async def run_session(
    modem: IridiumModem,
    power_line: GpioLine,
    mo: bytes,
    budget_s: float,
    *,
    settings: SessionSettings | None = None,
    on_mt: Callable[[bytes], None] | None = None,
) -> SessionRecord:
    """Send `mo` (b'': only check the mailbox) and fetch the MT messages waiting, within
    `budget_s` of loop time. `on_mt(payload)` is called with each MT as it is read (the
    record has them all too)."""
    loop = asyncio.get_running_loop()
    session = SbdSession(mo, budget_s, loop.time(), settings)
    try:
        while True:
            action = session.next_action(loop.time())
            if isinstance(action, Finish):
                break
            result = await _perform(modem, power_line, action)
            if modem.take_ring():
                session.note_ring()
            session.feed(result, loop.time())
            _trace(action, result)
            if on_mt is not None and isinstance(result, MtPayload):
                on_mt(result.payload)
    finally:
        if not session.finished:  # cancelled, or on_mt raised: the modem must not stay on
            with contextlib.suppress(DeviceError):
                modem.power_off(power_line)
    record = session.record()
    _log.info(
        "Iridium session: %s (%s) in %.0f s, %d SBDIX, %d MT",
        record.end,
        record.detail,
        record.duration_s,
        len(record.attempts),
        len(record.mt),
    )
    return record


async def _perform(modem: IridiumModem, line: GpioLine, action: Action) -> Result:
    try:
        match action:
            case PowerOn():
                await modem.power_on(line, action.boot_timeout_s)
            case PowerCycle():
                await modem.power_cycle(line, action.off_s, action.boot_timeout_s)
            case PowerOff():
                modem.power_off(line)
            case Wait():
                delay = action.until_s - asyncio.get_running_loop().time()
                if delay > 0:
                    await asyncio.sleep(delay)
            case CheckSignal():
                return Signal(await modem.signal_quality(timeout_s=action.timeout_s))
            case WriteMo():
                await modem.write_mo(action.payload, timeout_s=action.timeout_s)
            case Initiate():
                result = await modem.initiate_session(
                    answer_ring=action.answer_ring, timeout_s=action.timeout_s
                )
                return Sbdix(result)
            case ClearMo():
                await modem.clear_mo(timeout_s=action.timeout_s)
            case ReadMt():
                payload = await modem.read_mt(
                    expected_length=action.expected_length, timeout_s=action.timeout_s
                )
                return MtPayload(payload)
    except ModemTimeout as exc:
        return NoAnswer(str(exc))
    except SbdWriteError as exc:
        return MoRefused(exc.code, str(exc))
    except CorruptMtError as exc:
        return MtCorrupt(str(exc))
    except DeviceError as exc:
        if isinstance(action, PowerOn | PowerCycle):
            return NoAnswer(str(exc))
        return Failed(str(exc))
    return Done()


def _trace(action: Action, result: Result) -> None:
    if isinstance(result, Sbdix):
        r = result.result
        _log.info(
            "SBDIX: MO %d (MOMSN %d), MT %d (MTMSN %d, %d bytes), %d queued",
            r.mo_status,
            r.momsn,
            r.mt_status,
            r.mtmsn,
            r.mt_length,
            r.mt_queued,
        )
    elif isinstance(result, NoAnswer | Failed | MoRefused | MtCorrupt):
        _log.warning("%s: %s", type(action).__name__, result.detail)

"""NMEA 0183 from a GNSS receiver: byte framing and fix assembly. Pure: no I/O, no clock.

`NmeaReader` is fed whatever byte chunks the serial port gives and returns the complete
sentences whose `*hh` checksum is right. It resynchronises on `$`, skips u-blox UBX
binary frames (`B5 62 class id len_lo len_hi payload ck_a ck_b`) by their length once
they are complete and their Fletcher checksum is right, refuses sentences with a missing
or wrong checksum, caps the line length, and never holds more than one pending line or
one pending UBX frame.

`FixAssembler` turns sentences (GGA, RMC, and VTG/ZDA if present; talkers GP, GN, GL, GA,
GB/BD) into one `GnssFix` per epoch: GGA gives the position, quality, satellites and HDOP,
RMC the date, speed and course. An epoch is the UTC time field the sentences carry; the
fix is given when both GGA and RMC of an epoch have arrived, or, for an epoch that only
got one of them, as soon as a sentence of another epoch arrives (or on `flush()`). A
receiver that says it has no fix (GGA quality 0, RMC status V, RMC mode N) gives a fix
with `fix_quality` 0 and NaN position, speed and course: never a position.
"""

from __future__ import annotations

import datetime
import math
import re
from typing import Any

import pynmea2

from seabotd.immutable import immutable
from seabotd.messages import GnssFix

MAX_SENTENCE_BYTES = 100
"""NMEA 0183 allows 82 characters including `$` and CR LF; some receivers exceed it a
little (long GSV, proprietary sentences), so lines up to 100 bytes before the
terminator are accepted and longer ones refused."""

MAX_UBX_PAYLOAD = 1024
"""Longest UBX payload skipped as a frame (NAV-PVT is 92, NAV-SAT 8 + 12 per satellite).
A longer declared length is taken as noise, so a corrupt length field cannot make the
reader swallow kilobytes of NMEA."""

KNOT_M_S = 1852.0 / 3600.0
TALKERS = frozenset({"GP", "GN", "GL", "GA", "GB", "BD"})

_START = re.compile(rb"\$|\xb5b")
_LINE_STOP = re.compile(rb"[\r\n$\xb5]")
_PRINTABLE = re.compile(rb"\$[\x20-\x7e]*\Z")
_CHECKSUMMED = re.compile(rb"\$([^*]*)\*([0-9A-Fa-f]{2})\Z")
_USED = frozenset({"GGA", "RMC", "VTG", "ZDA"})
_CRLF = b"\r\n"


# ---------------------------------------------------------------- framing


@immutable
class ReaderStatistics:
    """What an `NmeaReader` saw since it was created.

    `bad_checksum` counts printable lines that start with `$` and end with a missing,
    malformed or wrong `*hh`; `garbage_bytes` every other byte dropped (outside any line
    or frame, truncated lines, lines with binary bytes, frames with a bad checksum),
    line terminators not included.
    """

    sentences: int
    bad_checksum: int
    too_long: int
    ubx_frames: int
    garbage_bytes: int


def nmea_checksum(body: bytes | str) -> int:
    """XOR of the characters between `$` and `*`."""
    data = body.encode("ascii") if isinstance(body, str) else body
    value = 0
    for byte in data:
        value ^= byte
    return value


def ubx_checksum(frame_body: bytes | bytearray) -> bytes:
    """The 8-bit Fletcher checksum (ck_a, ck_b) of class, id, length and payload."""
    a = b = 0
    for byte in frame_body:
        a = (a + byte) & 0xFF
        b = (b + a) & 0xFF
    return bytes((a, b))


def _garbage(data: bytes | bytearray) -> int:
    return len(data) - data.count(b"\r") - data.count(b"\n")


class NmeaReader:
    """Incremental framer: `feed(chunk)` returns the checksum-verified sentences it completes.

    Sentences are returned as text from `$` to the checksum (`$GNGGA,...*5A`), without the
    line terminator; a line ends at CR or LF. After `feed` returns, at most one partial
    line (`max_sentence` bytes) or one partial UBX frame (8 + `max_ubx_payload` bytes) is
    kept, so the buffer is bounded whatever the input.
    """

    __slots__ = (
        "_bad",
        "_buf",
        "_garbage",
        "_max_payload",
        "_max_sentence",
        "_sentences",
        "_too_long",
        "_ubx",
    )

    def __init__(
        self, max_sentence: int = MAX_SENTENCE_BYTES, max_ubx_payload: int = MAX_UBX_PAYLOAD
    ) -> None:
        if max_sentence < 10:
            raise ValueError("max_sentence must be at least 10")
        self._max_sentence = max_sentence
        self._max_payload = max_ubx_payload
        self._buf = bytearray()
        self._sentences = 0
        self._bad = 0
        self._too_long = 0
        self._ubx = 0
        self._garbage = 0

    @property
    def buffered(self) -> int:
        """Bytes held back waiting for the rest of a line or frame."""
        return len(self._buf)

    def statistics(self) -> ReaderStatistics:
        return ReaderStatistics(
            sentences=self._sentences,
            bad_checksum=self._bad,
            too_long=self._too_long,
            ubx_frames=self._ubx,
            garbage_bytes=self._garbage,
        )

    def feed(self, data: bytes | bytearray | memoryview) -> list[str]:
        """Add bytes; return the sentences completed by them, in order."""
        buf = self._buf
        buf += data
        out: list[str] = []
        pos = 0
        end = len(buf)
        while pos < end:
            start = _START.search(buf, pos)
            if start is None:
                # Keep a trailing 0xB5: it may be the first half of a UBX sync.
                keep = end - 1 if buf[end - 1] == 0xB5 else end
                self._garbage += _garbage(buf[pos:keep])
                pos = keep
                break
            s = start.start()
            if s > pos:
                self._garbage += _garbage(buf[pos:s])
                pos = s
            is_line = buf[s] == 0x24  # '$', else the UBX sync
            advanced = self._line(buf, s, end, out) if is_line else self._frame(buf, s, end)
            if advanced is None:
                break  # incomplete: wait for more bytes
            pos = advanced
        del buf[:pos]
        return out

    def _line(self, buf: bytearray, s: int, end: int, out: list[str]) -> int | None:
        limit = s + self._max_sentence
        stop = _LINE_STOP.search(buf, s + 1, min(end, limit + 1))
        if stop is None:
            if end <= limit:
                return None
            self._too_long += 1
            self._garbage += limit - s
            return limit
        e = stop.start()
        if buf[e] not in _CRLF:
            # Another start before the end of this line: the line was cut short.
            self._garbage += e - s
            return e
        if e - s > self._max_sentence:
            self._too_long += 1
            self._garbage += e - s
            return e
        line = bytes(buf[s:e])
        if _PRINTABLE.match(line) is None:
            self._garbage += len(line)
            return e
        match = _CHECKSUMMED.match(line)
        if match is None or nmea_checksum(match.group(1)) != int(match.group(2), 16):
            self._bad += 1
            return e
        self._sentences += 1
        out.append(line.decode("ascii"))
        return e

    def _frame(self, buf: bytearray, s: int, end: int) -> int | None:
        if end - s < 6:
            return None
        length = buf[s + 4] | (buf[s + 5] << 8)
        if length > self._max_payload:
            self._garbage += 1
            return s + 1
        total = 8 + length
        if end - s < total:
            return None
        if ubx_checksum(buf[s + 2 : s + 6 + length]) != buf[s + 6 + length : s + total]:
            # Not a frame (or a damaged one): drop the sync byte and look again, so a
            # sentence inside the would-be frame is still found.
            self._garbage += 1
            return s + 1
        self._ubx += 1
        return s + total


# ---------------------------------------------------------------- fixes


@immutable
class AssemblerStatistics:
    """Sentences an `FixAssembler` used, could not parse, or ignored (other types)."""

    used: int
    parse_errors: int
    ignored: int
    fixes: int


def _int(value: Any) -> int | None:
    if isinstance(value, int):
        return value
    try:
        return int(str(value))
    except ValueError:
        return None


def _float(value: Any) -> float:
    """A finite float, or NaN (pynmea2 returns the raw text when its conversion fails)."""
    if value is None or value == "":
        return math.nan
    try:
        number = float(value)
    except (TypeError, ValueError):
        return math.nan
    return number if math.isfinite(number) else math.nan


_COORD = re.compile(r"(\d{2,3})(\d{2}(?:\.\d+)?)\Z")


def _coordinate(text: str, hemisphere: str, positive: str, negative: str, max_deg: int) -> float:
    """Degrees from NMEA ddmm.mmmm / dddmm.mmmm and N/S or E/W; NaN unless well formed.

    pynmea2's own conversion turns an empty field into 0.0 degrees, a real place.
    """
    match = _COORD.match(text) if isinstance(text, str) else None
    if match is None or hemisphere not in (positive, negative):
        return math.nan
    degrees = int(match.group(1))
    minutes = float(match.group(2))
    if minutes >= 60.0:
        return math.nan
    value = degrees + minutes / 60.0
    if value > max_deg:
        return math.nan
    return value if hemisphere == positive else -value


def _position(msg: Any) -> tuple[float, float] | None:
    lat = _coordinate(msg.lat, msg.lat_dir, "N", "S", 90)
    lon = _coordinate(msg.lon, msg.lon_dir, "E", "W", 180)
    if math.isnan(lat) or math.isnan(lon):
        return None
    return lat, lon


_TIME = re.compile(r"(\d{2})(\d{2})(\d{2})(\.\d+)?\Z")


def _utc(date: tuple[int, int, int] | None, key: str) -> str:
    """RFC 3339 UTC from (year, month, day) and the hhmmss[.sss] field; '' if either is bad."""
    match = _TIME.match(key)
    if date is None or match is None:
        return ""
    year, month, day = date
    hour, minute, second = (int(g) for g in match.groups()[:3])
    try:
        datetime.date(year, month, day)
    except ValueError:
        return ""
    if not (hour < 24 and minute < 60 and second < 61):  # 60: a leap second
        return ""
    fraction = match.group(4) or ""
    millis = round(float(fraction) * 1000) if fraction else 0
    if millis >= 1000:
        millis = 999
    text = f"{year:04d}-{month:02d}-{day:02d}T{hour:02d}:{minute:02d}:{second:02d}"
    return f"{text}.{millis:03d}Z" if millis else f"{text}Z"


def _rmc_date(text: Any) -> tuple[int, int, int] | None:
    if not isinstance(text, str) or not re.fullmatch(r"\d{6}", text):
        return None
    day, month, yy = int(text[0:2]), int(text[2:4]), int(text[4:6])
    # Two-digit years: 80..99 are 1980..1999 (GPS started in 1980), the rest 20xx.
    return (1900 + yy if yy >= 80 else 2000 + yy), month, day


class _Epoch:
    __slots__ = ("course", "date", "gga", "key", "rmc", "speed", "time_s")

    def __init__(self, key: str, time_s: float) -> None:
        self.key = key
        self.time_s = time_s
        self.gga: Any = None
        self.rmc: Any = None
        self.date: tuple[int, int, int] | None = None
        self.speed = math.nan
        self.course = math.nan


class FixAssembler:
    """Sentences in, one `GnssFix` per epoch out. `time_s` is the caller's clock.

    A fix's `time_s` is the `time_s` given with the first sentence of its epoch. Every
    sentence is parsed on its own; one pynmea2 cannot parse (or whose fields are
    nonsense) is counted and dropped, never raised.
    """

    __slots__ = ("_emitted_key", "_fixes", "_ignored", "_parse_errors", "_pending", "_used")

    def __init__(self) -> None:
        self._pending: _Epoch | None = None
        self._emitted_key: str | None = None
        self._used = 0
        self._parse_errors = 0
        self._ignored = 0
        self._fixes = 0

    def statistics(self) -> AssemblerStatistics:
        return AssemblerStatistics(self._used, self._parse_errors, self._ignored, self._fixes)

    @property
    def waiting(self) -> bool:
        """An epoch has one of its sentences and waits for the other: a fix just given
        while one waits was a half epoch, flushed by the next epoch's first sentence."""
        return self._pending is not None

    def add(self, sentence: str, time_s: float) -> list[GnssFix]:
        """Take one sentence; return the fixes it completes (zero, one, or rarely two)."""
        try:
            return self._add(sentence, time_s)
        except (pynmea2.ParseError, ValueError, AttributeError, TypeError, IndexError):
            self._parse_errors += 1
            return []

    def flush(self) -> list[GnssFix]:
        """The fix of the epoch still waiting for its other sentence, if any."""
        pending, self._pending = self._pending, None
        if pending is None or (pending.gga is None and pending.rmc is None):
            return []
        return [self._fix(pending)]

    def _add(self, sentence: str, time_s: float) -> list[GnssFix]:
        kind = sentence[3:6]
        if sentence[1:3] not in TALKERS or kind not in _USED or sentence[6:7] != ",":
            self._ignored += 1  # GSA, GSV, GLL, TXT, proprietary...: not parsed at all
            return []
        msg = pynmea2.parse(sentence)
        if kind == "VTG":
            # No time field: it belongs to the epoch being assembled, if any.
            if self._pending is not None:
                epoch = self._pending
                if math.isnan(epoch.speed):
                    epoch.speed = _float(msg.spd_over_grnd_kmph) / 3.6
                if math.isnan(epoch.course):
                    epoch.course = _float(msg.true_track)
            self._used += 1
            return []
        key = msg.data[0] if msg.data else ""
        if _TIME.match(key) is None:
            self._parse_errors += 1
            return []
        if key == self._emitted_key:
            self._ignored += 1  # late sentence of an epoch already given (or a repeat)
            return []
        out: list[GnssFix] = []
        if self._pending is not None and self._pending.key != key:
            out += self.flush()
        if self._pending is None:
            self._pending = _Epoch(key, time_s)
        epoch = self._pending
        self._used += 1
        if kind == "GGA":
            if epoch.gga is None:
                epoch.gga = msg
        elif kind == "RMC":
            if epoch.rmc is None:
                epoch.rmc = msg
                epoch.date = _rmc_date(msg.data[8] if len(msg.data) > 8 else "") or epoch.date
                epoch.speed = _float(msg.spd_over_grnd) * KNOT_M_S
                epoch.course = _float(msg.true_course)
        else:  # ZDA
            day, month, year = _int(msg.day), _int(msg.month), _int(msg.year)
            if epoch.date is None and day is not None and month is not None and year:
                epoch.date = (year, month, day)
        if epoch.gga is not None and epoch.rmc is not None:
            self._pending = None
            out.append(self._fix(epoch))
        return out

    def _fix(self, epoch: _Epoch) -> GnssFix:
        self._emitted_key = epoch.key
        self._fixes += 1
        gga, rmc = epoch.gga, epoch.rmc
        valid = True
        quality = 0
        satellites = 0
        hdop = math.nan
        position: tuple[float, float] | None = None
        if gga is not None:
            quality = _int(gga.data[5] if len(gga.data) > 5 else "") or 0
            satellites = max(0, _int(gga.data[6] if len(gga.data) > 6 else "") or 0)
            hdop = _float(gga.data[7] if len(gga.data) > 7 else "")
            valid = quality > 0
            position = _position(gga)
        if rmc is not None:
            mode = rmc.data[11] if len(rmc.data) > 11 else ""
            status = rmc.data[1] if len(rmc.data) > 1 else ""
            if status != "A" or mode == "N":
                valid = False
            if gga is None:
                quality = 1
            if position is None:
                position = _position(rmc)
        if position is None:
            valid = False
        utc = _utc(epoch.date, epoch.key)
        if not valid or position is None:
            return GnssFix(
                epoch.time_s, utc, math.nan, math.nan, 0, satellites, hdop, math.nan, math.nan
            )
        return GnssFix(
            time_s=epoch.time_s,
            utc=utc,
            lat_deg=position[0],
            lon_deg=position[1],
            fix_quality=quality,
            satellites=satellites,
            hdop=hdop,
            speed_m_s=epoch.speed,
            course_deg=epoch.course,
        )

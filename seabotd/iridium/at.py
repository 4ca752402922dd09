"""The 9602/9603 SBD AT replies as the float reads them (docs/hardware.md): the limits,
the result codes, `+SBDIX`/`+CSQ` parsing and the SBD checksum. Pure: no I/O, no clock;
`seabotd.drivers.iridium` speaks them to the modem, `seabotd.iridium.session` decides on
them.
"""

from __future__ import annotations

from seabotd.immutable import immutable

MO_MAX_BYTES = 340
"""The largest MO message (`AT+SBDWB`) of a 9602/9603."""
MT_MAX_BYTES = 270
"""The largest MT message a 9602/9603 receives."""
MO_SUCCESS = range(0, 5)
"""MO status codes 0-4: the MO message (if any) was transferred."""
MO_NO_SERVICE = 32
MT_NONE, MT_RECEIVED, MT_ERROR = 0, 1, 2
WRITE_RESULTS = {
    0: "written",
    1: "payload not received in time",
    2: "bad checksum",
    3: "bad size",
}
RING = "SBDRING"


@immutable
class SbdixResult:
    """One `+SBDIX:` line."""

    mo_status: int
    momsn: int
    mt_status: int
    mtmsn: int
    mt_length: int
    mt_queued: int

    @property
    def mo_ok(self) -> bool:
        """The MO message, if any, reached the gateway (status 0-4)."""
        return self.mo_status in MO_SUCCESS

    @property
    def no_service(self) -> bool:
        return self.mo_status == MO_NO_SERVICE

    @property
    def mt_received(self) -> bool:
        """An MT message is now in the modem's MT buffer (read it with `read_mt`)."""
        return self.mt_status == MT_RECEIVED


def sbd_checksum(data: bytes) -> bytes:
    """The SBD checksum of `data`: the low 16 bits of its byte sum, high byte first."""
    return (sum(data) & 0xFFFF).to_bytes(2, "big")


def parse_sbdix(line: str) -> SbdixResult:
    """`+SBDIX: 0, 12, 1, 3, 40, 0` as an `SbdixResult`; ValueError otherwise."""
    head, sep, rest = line.partition(":")
    if not sep or head.strip().upper() != "+SBDIX":
        raise ValueError(f"not an +SBDIX line: {line!r}")
    fields = [f.strip() for f in rest.split(",")]
    if len(fields) != 6 or not all(f.isdigit() for f in fields):
        raise ValueError(f"+SBDIX needs 6 numbers: {line!r}")
    return SbdixResult(*(int(f) for f in fields))


def parse_csq(line: str) -> int:
    """`+CSQ:4` (or `+CSQF:4`) as 4; ValueError otherwise."""
    head, sep, rest = line.partition(":")
    if not sep or head.strip().upper() not in ("+CSQ", "+CSQF"):
        raise ValueError(f"not a +CSQ line: {line!r}")
    value = rest.strip()
    if not value.isdigit() or not 0 <= int(value) <= 5:
        raise ValueError(f"signal quality must be 0-5: {line!r}")
    return int(value)

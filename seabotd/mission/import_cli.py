"""`seabotd mission import FILE.xml [-o FILE.toml]`: a SeaBot XML mission as a seabotd
TOML mission (docs/mission.md, "Importing SeaBot XML missions").

The TOML goes to standard output, or into `-o FILE` (written only once the conversion
succeeded). Each element the TOML format cannot express yet is named on standard error,
``seabotd: warning: FILE:LINE: ...``, and in the file's header comment; the rest is
converted. Exit status 0 (warnings or not), 2 for a file that cannot be converted: one
line ``seabotd: error: FILE[:LINE]: ...``.
"""

from __future__ import annotations

import argparse
import os
import stat
import sys
from pathlib import Path
from typing import TextIO

from seabotd.errors import MissionError
from seabotd.files import read_capped, write_atomic
from seabotd.mission.xml_import import (
    DIALECTS,
    MAX_XML_BYTES,
    XmlImportError,
    convert,
    format_conversion,
    parse_utc_offset,
)
from seabotd.usage import OneLineParser

EXIT_OK = 0
EXIT_ERROR = 2


def _parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="seabotd mission import",
        description="Convert a SeaBot XML mission (the first SeaBot's ROS 1 software, or "
        "its ROS 2 successor) to a seabotd TOML mission. What the TOML format cannot "
        "express yet (GNSS targets, temperature modes, thrusters) is named on standard "
        "error and left out.",
    )
    parser.add_argument("xml", type=Path, metavar="FILE.xml", help="the SeaBot XML mission")
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        metavar="FILE.toml",
        help="write the mission here (default: standard output)",
    )
    parser.add_argument(
        "--dialect",
        choices=("auto", *DIALECTS),
        default="auto",
        help="seabot1 (ROS 1) or seabot2 (ROS 2); default: detected from the elements",
    )
    parser.add_argument(
        "--utc-offset",
        default="+00:00",
        metavar="+HH:MM",
        help="the file's start_time_utc is local time at this offset from UTC "
        "(default: it is UTC, as its name says)",
    )
    return parser


def _read(path: Path) -> str:
    """The file's text: at most 1 MiB of UTF-8."""
    data = read_capped(path, MAX_XML_BYTES, "an XML mission", XmlImportError)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise XmlImportError(f"{path}:{line}: not UTF-8 text (byte {exc.start})") from None


def _write(path: Path, text: str) -> None:
    """`text` into `path`, whole or not at all (a temporary file renamed over it), with
    the mode a new file gets (the umask's), never over anything but a regular file: a
    device (`-o /dev/null` as root) or a symbolic link would be replaced by the file."""
    if not path.name:
        raise MissionError(f"{path}: not a file name")
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise MissionError(f"{path}: cannot write: {exc.strerror or exc}") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        what = "a symbolic link" if stat.S_ISLNK(st.st_mode) else "not a regular file"
        raise MissionError(f"{path}: {what}: name a new or a regular file")
    try:
        # Public: mkstemp makes it 0600, and the service reads it too.
        write_atomic(path, text, public=True)
    except OSError as exc:
        raise MissionError(f"{path}: cannot write: {exc.strerror or exc}") from None


def mission_import_main(
    argv: list[str], stdout: TextIO | None = None, stderr: TextIO | None = None
) -> int:
    """`seabotd mission import FILE.xml [-o FILE.toml] [--dialect D] [--utc-offset O]`."""
    out = stdout if stdout is not None else sys.stdout
    err = stderr if stderr is not None else sys.stderr
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, or a usage error (already printed)
        return exc.code if isinstance(exc.code, int) else EXIT_ERROR
    try:
        offset = parse_utc_offset(args.utc_offset)
    except ValueError as exc:
        print(f"seabotd: error: --utc-offset: {exc}", file=err)
        return EXIT_ERROR
    if args.output is not None and args.output.resolve() == args.xml.resolve():
        print(f"seabotd: error: {args.output}: would overwrite the XML mission", file=err)
        return EXIT_ERROR
    try:
        text = _read(args.xml)
        conversion = convert(
            text,
            str(args.xml),
            dialect=None if args.dialect == "auto" else args.dialect,
            utc_offset=offset,
        )
        toml = format_conversion(conversion)
        for warning in conversion.warnings:
            print(f"seabotd: warning: {warning}", file=err)
        if args.output is None:
            out.write(toml)
        else:
            _write(args.output, toml)
    except MissionError as exc:
        print(f"seabotd: error: {exc}", file=err)
        return EXIT_ERROR
    return EXIT_OK

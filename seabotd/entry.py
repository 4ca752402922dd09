"""The `seabotd` command's entry point: light, so that a stop signal or Ctrl-C that comes
while the command line's modules are still being imported is one line too, not a
traceback (the imports take most of a second on a Raspberry Pi)."""

from __future__ import annotations

import signal
import sys
from types import FrameType

_HOW: dict[int, str] = {signal.SIGTERM: "terminated", signal.SIGHUP: "hung up"}


class _Stopped(BaseException):
    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _stop(signum: int, frame: FrameType | None) -> None:
    raise _Stopped(signum)


def main() -> int:
    """Import the command line under this module's own signal handlers, then run it
    (`seabotd.cli.main` installs its own)."""
    previous = {signum: signal.signal(signum, _stop) for signum in _HOW}
    try:
        from seabotd.cli import main as cli_main
    except KeyboardInterrupt:
        print("seabotd: interrupted", file=sys.stderr)
        return 130
    except _Stopped as stop:
        print(f"seabotd: {_HOW[stop.signum]}", file=sys.stderr)
        return 128 + stop.signum
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)
    return cli_main()

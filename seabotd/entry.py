"""The `seabotd` command's entry point: light, so that a stop signal or Ctrl-C that comes
while the command line's modules are still being imported is one line too, not a
traceback (the imports take most of a second on a Raspberry Pi)."""

from __future__ import annotations

import signal
import sys
from types import FrameType

STOPPED_HOW: dict[int, str] = {
    signal.SIGTERM: "terminated",
    signal.SIGHUP: "hung up",
    signal.SIGQUIT: "quit",
    signal.SIGUSR1: "user signal 1",
    signal.SIGUSR2: "user signal 2",
    signal.SIGALRM: "alarm",
}
"""The signals that stop seabotd as cleanly as Ctrl-C, and the word each is reported
with (exit 128 + the signal); `seabotd.cli` uses the same. Every signal whose default
action would kill the process is here (but SIGKILL, which cannot be caught, and those
Python ignores: SIGPIPE, SIGXFSZ): without a handler a stray `kill -USR1` ended a
mission with the piston wherever it was and the log unfinished."""

IGNORED_AT_START: set[int] = set()
"""Stop signals the process was started with ignored (`nohup` ignores SIGHUP): they stay
ignored, as their starter asked."""


def note_ignored_signals() -> None:
    """Remember the stop signals ignored now: call it before any handler is set."""
    IGNORED_AT_START.update(s for s in STOPPED_HOW if signal.getsignal(s) == signal.SIG_IGN)


def stop_signals() -> tuple[int, ...]:
    """The signals seabotd stops on: `STOPPED_HOW`'s, but those ignored at start."""
    return tuple(s for s in STOPPED_HOW if s not in IGNORED_AT_START)


def main() -> int:
    """Import the command line with stop signals held (not raised: an exception raised
    inside an import can be swallowed or rewrapped by the module being imported, and
    the signal lost), then act on one, or run it (`seabotd.cli.main` installs its own
    handlers)."""
    held: list[int] = []
    note_ignored_signals()

    def hold(signum: int, frame: FrameType | None) -> None:
        held.append(signum)

    held_signals = list(stop_signals())
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:  # a background job's is
        # Ctrl-C too: raised inside pydantic's class creation, a KeyboardInterrupt came
        # out as "RuntimeError: Error calling __set_name__", a traceback and exit 1.
        held_signals.append(signal.SIGINT)
    previous = {signum: signal.signal(signum, hold) for signum in held_signals}
    try:
        from seabotd.cli import main as cli_main
    except KeyboardInterrupt:
        print("seabotd: interrupted", file=sys.stderr)
        return 130
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)
    if held:
        print(f"seabotd: {STOPPED_HOW.get(held[0], 'interrupted')}", file=sys.stderr)
        return 128 + held[0]
    code = cli_main(exiting=True)
    # Everything is done and said, the status decided: a stop signal in the exit that
    # follows would only kill the process by its default action, with another status
    # than the one printed (SIGHUP's after a SIGUSR1's line), or a core (SIGQUIT); a
    # Ctrl-C would raise a traceback.
    for signum in (*STOPPED_HOW, signal.SIGINT):
        signal.signal(signum, signal.SIG_IGN)
    return code


if __name__ == "__main__":
    sys.exit(main())

"""The `seabotd` command line.

    seabotd [--sim] [--config FILE] [--mission FILE] [--speed FACTOR|max] [--log-dir DIR]
    seabotd design [--config FILE] [--json]
    seabotd mission check MISSION.toml [--config FILE] [--json]
    seabotd probe [--config FILE] [--sim] [--json]
    seabotd calibrate imu [--config FILE] [--sim] [--duration S] [--out FILE]
    seabotd shore router|watch|record|command|mission upload|foxglove|keygen ...
    seabotd iridium encode-mission|encode-command|decode ...
    seabotd log summary|plot|export|track FILE.mcap ...
    seabotd mission import FILE.xml [-o FILE.toml]

Exit status: 0 done; 1 a failure while running (a device, or the mission did not run as
planned: ``seabotd: mission failed: <cause>`` after the log and summary); 2 bad input
(a file, ``--speed`` outside 0.01..10000, a ``--log-dir`` that cannot be written or has
less than 16 MiB free); 130 interrupted (Ctrl-C), 143 terminated (SIGTERM), 129 hung up
(SIGHUP), 131 quit (SIGQUIT), 138, 140, 142 (SIGUSR1, SIGUSR2, SIGALRM), whenever it
comes; 141 when the reader of the output went away. Every error is one ``seabotd: ...``
line on stderr, never a traceback. A stop while the mission runs
is clean: piston sent out, MCAP file closed.
"""

from __future__ import annotations

if __name__ == "__main__":
    # `python -m seabotd.cli`: through the light entry point, as `seabotd` is, so that a
    # stop signal or Ctrl-C while the modules below are imported is one line, not a
    # traceback (entry imports this module again, as `seabotd.cli`, under its handlers).
    from seabotd.entry import main as _entry_main

    raise SystemExit(_entry_main())

import argparse
import asyncio
import logging
import math
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import resources
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any, TypeVar

from pydantic import ValidationError

from seabotd.clock import VirtualTimeLoop
from seabotd.config import Config, format_validation_error, load_config
from seabotd.entry import STOPPED_HOW, note_ignored_signals, stop_signals
from seabotd.errors import ConfigError, MissionError, SeabotError
from seabotd.hardware import hardware_devices
from seabotd.mission.accept import accept_mission
from seabotd.mission.model import Mission, format_mission, load_mission
from seabotd.mission.runner import REFUSED
from seabotd.sim.report import format_summary
from seabotd.state import FloatState, StateFile
from seabotd.usage import OneLineParser

if TYPE_CHECKING:
    from seabotd.daemon import RunResult
    from seabotd.mission.spool import Spool
    from seabotd.net.link import CounterStore, FloatLink

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 2, 130, 143
EXIT_BROKEN_PIPE = 128 + 13  # SIGPIPE

SPEED_MIN, SPEED_MAX = 0.01, 10_000.0
"""The factors of real time `--speed` accepts (beyond, use `--speed max`)."""

MIN_TIMED_WALL_S = 0.05
"""A run shorter than this in wall time gets no speed-up figure (it would be noise)."""

MIN_FREE_BYTES = 16 * 1024 * 1024
"""A run is refused when the log directory's filesystem has less free space (16 MiB)."""


def bundled(name: str) -> Path:
    """A file shipped with seabotd under config/ (default missions)."""
    return Path(str(resources.files("seabotd") / "data" / name))


def _speed(text: str) -> float | None:
    if text == "max":
        return None
    try:
        if "_" in text:  # float() reads 1_0 as 10: no factor is written so
            raise ValueError(text)
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number or 'max'") from None
    if not (math.isfinite(value) and SPEED_MIN <= value <= SPEED_MAX):
        raise argparse.ArgumentTypeError(
            f"{text!r}: a factor of real time must be within {SPEED_MIN:g}..{SPEED_MAX:g} "
            "(or max, as fast as possible)"
        )
    return value


def _dir_path(text: str) -> Path:
    if not text.strip():
        # Path("") is the current directory: an empty --log-dir recorded there unsaid.
        raise argparse.ArgumentTypeError("an empty path (say . for the current directory)")
    return Path(text)


def _float_id(text: str) -> str:
    if not re.fullmatch(r"[A-Za-z0-9_-]{1,64}", text):
        raise argparse.ArgumentTypeError(
            f"{text[:80]!r}: 1 to 64 letters, digits, '_' or '-' (it names Zenoh keys and logs)"
        )
    return text


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="seabotd",
        description=(
            "SeaBot profiling float daemon. Subcommands: design, mission check, probe, "
            "calibrate imu."
        ),
    )
    p.add_argument("--sim", action="store_true", help="run against the simulated float")
    p.add_argument("--config", type=Path, help="float configuration (TOML); default: bundled")
    p.add_argument(
        "--mission", type=Path, help="mission file (TOML); default: the bundled demo mission"
    )
    p.add_argument(
        "--speed",
        type=_speed,
        default=1.0,
        metavar="FACTOR|max",
        help="simulation speed: a factor of real time, or max (default 1)",
    )
    p.add_argument("--log-dir", type=_dir_path, default=Path("runs"), help="MCAP directory (runs/)")
    p.add_argument("--no-log", action="store_true", help="do not record MCAP")
    p.add_argument(
        "--serve",
        action="store_true",
        help="stay alive at the surface after the mission (or from the start, without "
        "--mission), taking missions from the spool, Zenoh and Iridium",
    )
    p.add_argument(
        "--state-dir",
        type=_dir_path,
        help="keep the float's progress here: a restart resumes the unfinished mission "
        "(on the float: /var/lib/seabotd; in simulation: none unless given)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--float-id", type=_float_id, help="this float's id (default: the configuration's float_id)"
    )
    p.add_argument(
        "--zenoh", action="store_true", help="publish telemetry and take commands over Zenoh"
    )
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="a Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable; implies "
        "--zenoh)",
    )
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="a Zenoh endpoint to listen on (repeatable; implies --zenoh)",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    return p


def _fail(message: str, code: int) -> int:
    print(f"seabotd: error: {message}", file=sys.stderr)
    return code


def _log_path(log_dir: Path, float_id: str, when: datetime) -> Path:
    """The first file of a new run's log, ``<float_id>-<UTC>-0001.mcap`` (the recorder
    rotates into ``-0002``...: `seabotd.logfiles`)."""
    from seabotd.logfiles import new_run_path

    with suppress(OSError):  # the recorder will say why it cannot start; the run goes on
        log_dir.mkdir(parents=True, exist_ok=True)
    return new_run_path(log_dir, float_id, when)


def _log_dir_problem(log_dir: Path) -> str | None:
    """Create the MCAP directory and check a log can be written there: why not, or None.

    Checked before the run starts: writable (a real probe file, not only the mode bits)
    and at least `MIN_FREE_BYTES` free on its filesystem.
    """
    where = f"--log-dir {log_dir}"
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        return f"{where}: exists and is not a directory"
    except OSError as exc:
        return f"{where}: cannot create it: {exc.strerror or exc}"
    if not os.access(log_dir, os.W_OK | os.X_OK):
        return f"{where}: not writable"
    try:
        fd, probe = tempfile.mkstemp(prefix=".seabotd-probe-", dir=log_dir)
        try:
            os.write(fd, b"seabotd\n")
        finally:
            os.close(fd)
            os.unlink(probe)
        free = shutil.disk_usage(log_dir).free
    except OSError as exc:
        return f"{where}: cannot write there: {exc.strerror or exc}"
    if free < MIN_FREE_BYTES:
        return (
            f"{where}: only {free / 2**20:.1f} MiB free on its filesystem; a run needs "
            f"{MIN_FREE_BYTES // 2**20} MiB"
        )
    return None


class _Progress:
    """tqdm bar over mission time (lazy import: only long runs need it)."""

    def __init__(self, total_s: float) -> None:
        from tqdm import tqdm

        self._bar = tqdm(
            total=round(total_s),
            unit="s",
            desc="mission",
            file=sys.stderr,
            mininterval=0.5,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s mission time "
            "[{elapsed}<{remaining}]",
        )
        self._done = 0

    def __call__(self, elapsed_s: float) -> None:
        step = round(elapsed_s) - self._done
        if step > 0:
            self._bar.update(step)
            self._done += step

    def close(self) -> None:
        self._bar.close()


E = TypeVar("E", bound=BaseException)


def _first_error(exc: BaseException, kind: type[E]) -> E | None:
    """The first `kind` in `exc`, searching exception groups depth first."""
    if isinstance(exc, kind):
        return exc
    if isinstance(exc, BaseExceptionGroup):
        for inner in exc.exceptions:
            found = _first_error(inner, kind)
            if found is not None:
                return found
    return None


def run(args: argparse.Namespace) -> int:
    from seabotd.daemon import run_missions
    from seabotd.sim.hardware import sim_epoch

    mission_path = args.mission or bundled("missions/default.toml")
    first_mission = not args.serve or args.mission is not None
    try:
        cfg: Config = _with_arguments(load_config(args.config), args)
        key, counters = _key_and_counter(
            cfg.commands.key_file, cfg.commands.counter_file, "[commands]"
        )
        mt_key, mt_counters = _key_and_counter(
            cfg.iridium.key_file, cfg.iridium.counter_file, "[iridium]", MT_COUNTER_MAX
        )
        mission: Mission = load_mission(mission_path)
        for warning in accept_mission(mission, cfg, str(mission_path)):
            print(f"seabotd: warning: {warning}", file=sys.stderr)
    except SeabotError as exc:
        return _fail(str(exc), EXIT_USAGE)
    except ArithmeticError as exc:  # the envelope's rules overflow at extreme values
        return _fail(f"{mission_path}: the mission check cannot be computed ({exc})", EXIT_USAGE)
    try:
        kept = _state(args, cfg, mission, mission_path)
    except SeabotError as exc:
        return _fail(str(exc), EXIT_USAGE)
    if kept.already_done and not args.serve:
        return EXIT_FAILED if kept.failed else EXIT_OK
    if kept.already_done:
        first_mission = False
    state_file, resume, latched, mission = kept.file, kept.resume, kept.latched, kept.mission
    spool = None
    spool_dir = cfg.mission.spool_dir or (
        str(args.state_dir / "spool") if args.serve and args.state_dir else None
    )
    if spool_dir is not None:
        from seabotd.mission.spool import Spool
        from seabotd.net.link import MissionDesk

        spool = Spool(Path(spool_dir), cfg, MissionDesk())
        problem = spool.problem()
        if problem is not None:
            return _fail(problem, EXIT_USAGE)
        print(f"seabotd: missions dropped in {spool_dir} are run", file=sys.stderr)
    first: Mission | None = mission if first_mission or resume is not None else None
    if resume is not None and resume.world and args.sim:
        # The simulated clock goes on from the checkpoint, as the float's world does.
        cfg = cfg.model_copy(update={"sim": cfg.sim.model_copy(update={"start_utc": resume.utc})})
    logging_on = not args.no_log and cfg.recorder.enabled
    if logging_on:
        problem = _log_dir_problem(args.log_dir)
        if problem is not None and (not args.sim or kept.resume is not None):
            # On the float, or with a mission to take up (the float may be under water),
            # a log is not worth the float: old logs make room if they may, else the
            # run goes on unrecorded, the recorder reported down (safety warns).
            from seabotd.logfiles import enforce_dir_limit

            if enforce_dir_limit(args.log_dir, cfg.recorder.max_dir_bytes):
                problem = _log_dir_problem(args.log_dir)
            if problem is not None:
                print(f"seabotd: warning: {problem}: the log may fail", file=sys.stderr)
                problem = None
        if problem is not None:
            return _fail(problem, EXIT_USAGE)
    if not args.sim:
        if not Path(cfg.i2c.device).exists():
            return _fail(
                f"hardware mode needs the float's I2C bus {cfg.i2c.device}; on a laptop use --sim",
                EXIT_FAILED,
            )
        return _run_hardware(
            cfg, first, args, logging_on, (key, counters, mt_key, mt_counters), kept, spool
        )
    real = hardware_devices(cfg)
    if real and args.speed != 1.0:
        # A real device lives in real time: so must the simulated float around it.
        return _fail(
            f'{", ".join(real)} on backend = "hardware": the simulation runs in real time: '
            "use --speed 1 (not max or another factor)",
            EXIT_USAGE,
        )
    if real:
        print(f"seabotd: real devices in the simulation: {', '.join(real)}", file=sys.stderr)

    log_path_for = None
    logs: list[Path] = []
    if logging_on:

        def log_path_for(m: Mission) -> Path:
            logs.append(_log_path(args.log_dir, cfg.float_id, sim_epoch(cfg, m)))
            return logs[-1]

    pace = "max speed" if args.speed is None else f"{args.speed:g}x real time"
    if first is None:
        print(f"seabotd: serving at {pace}: at the surface, waiting for missions", file=sys.stderr)
    else:
        what = "the mission of the state" if resume is not None else mission_path
        print(
            f"seabotd: simulating {what} ({first.duration_s / 3600:.2f} h, "
            f"{len(first.waypoint)} waypoints) at {pace}"
            + (", then serving" if args.serve else ""),
            file=sys.stderr,
        )
    progress = None
    if args.speed is None and not args.no_progress and first is not None:
        progress = _Progress(first.duration_s)
    speed = args.speed

    def factory() -> asyncio.AbstractEventLoop:
        return VirtualTimeLoop(speed=speed)

    code, results = _execute(
        factory,
        lambda: run_missions(
            cfg,
            first,
            log_path_for=log_path_for,
            progress=progress,
            key=key,
            counters=counters,
            iridium_key=mt_key,
            iridium_counters=mt_counters,
            link_ready=_announce_link,
            state=state_file,
            resume=resume,
            latched=latched,
            spool=spool,
            serve=args.serve,
        ),
    )
    if progress is not None:
        progress.close()
    result = None
    _print_logs(logs)
    for n, result in enumerate(results or ()):
        if n:
            print(f"seabotd: mission {n + 1}, received while mission {n} ran", file=sys.stderr)
        if result.failure is not None and result.failure.startswith(REFUSED):
            print("no stop table: the mission never dived")  # its cause is printed below
        elif result.summary is not None:
            print(format_summary(result.summary))
        speed = (
            f" ({result.sim_time_s / result.wall_time_s:.0f}x real time)"
            if result.wall_time_s >= MIN_TIMED_WALL_S
            else ""  # too short to time: no absurd ratio
        )
        print(f"simulated {result.sim_time_s:.0f} s in {result.wall_time_s:.1f} s{speed}")
    return _failed(result, code)


@dataclass(frozen=True)
class _Kept:
    """What the state directory says of this start (`seabotd.state`)."""

    file: StateFile | None
    mission: Mission
    resume: FloatState | None = None
    latched: str = ""
    already_done: bool = False
    failed: str = ""
    """How the mission done already failed ('' when it ran as planned)."""


def _state(args: argparse.Namespace, cfg: Config, mission: Mission, mission_path: Path) -> _Kept:
    """Read `--state-dir`: an unfinished mission is resumed (whatever `--mission` says),
    the mission given is not dived again when the state says it ran to its end, and a
    latched emergency is carried into whatever runs."""
    from seabotd.state import StateError, mission_digest

    if args.state_dir is None:
        return _Kept(None, mission)
    file = StateFile(args.state_dir)
    problem = file.problem()
    if problem is not None and file.read_only and (not args.sim or file.path.exists()):
        # On the float, or with a state to take up (the float may be under water): a
        # card remounted read-only must not keep it from coming back.
        print(
            f"seabotd: warning: {problem}: the float's progress is not kept from here",
            file=sys.stderr,
        )
        problem = None
    problem = problem or file.lock()
    if problem is not None:
        raise ConfigError(problem)
    try:
        previous = file.load()
        resumed = (
            _resumed_mission(file.path, previous, cfg)
            if previous is not None and previous.mission_toml and not previous.done
            else None
        )
    except (StateError, MissionError) as exc:
        # Refusing to start would leave the float, restarted by systemd, refusing for
        # ever (only the piston board's watchdog would bring it up). It starts, with an
        # emergency latched: at the surface, reporting, serving; no dive until a signed
        # clear-emergency. The damaged file is kept aside for a post-mortem.
        aside = file.set_aside()
        where = f"set aside as {aside}" if aside is not None else "it could not be set aside"
        cause = f"the float's state cannot be taken up ({exc}; {where})"
        if aside is not None:
            # The latch written at once: a start that stops before its first checkpoint
            # (a bad --log-dir) left no state, and the next start dived.
            with suppress(StateError):
                file.save(FloatState(emergency=cause))
        print(
            f"seabotd: warning: {cause}: staying at the surface, no dive until a signed "
            f"clear-emergency (Zenoh or Iridium), or {file.path} is removed",
            file=sys.stderr,
        )
        return _Kept(file, mission, latched=cause)
    if previous is None or not previous.mission_toml:
        return _Kept(file, mission, latched=previous.emergency if previous else "")
    if resumed is not None:
        print(
            f"seabotd: resuming the unfinished mission of {file.path} (waypoint "
            f"{previous.waypoint}, {previous.phase or 'starting'}, started {previous.start_utc})",
            file=sys.stderr,
        )
        return _Kept(file, resumed, resume=previous, latched=previous.emergency)
    if previous.origin_sha256 == mission_digest(format_mission(mission)):
        # How it ended, not what latched since (an operator's abort while idle after it).
        failed = previous.failure
        how = f" and failed: {failed}" if failed else ""
        if previous.emergency and previous.emergency != failed:
            how += f"; an emergency is latched since: {previous.emergency}"
        print(
            f"seabotd: {mission_path} was run to its end already ({file.path}, "
            f"{previous.utc}){how}: not diving it again (remove that file to run it again)",
            file=sys.stderr,
        )
        return _Kept(file, mission, latched=previous.emergency, already_done=True, failed=failed)
    return _Kept(file, mission, latched=previous.emergency)


def _resumed_mission(path: Path, previous: FloatState, cfg: Config) -> Mission:
    """The unfinished mission of a state, checked as a new one is: its text against its
    digest, and through the gate of today's configuration (`accept_mission`), so a
    damaged or tampered state is refused (StateError, MissionError), never dived."""
    from seabotd.config import loads_toml
    from seabotd.mission.model import parse_mission
    from seabotd.state import StateError, mission_digest

    source = f"{path}: mission"
    if mission_digest(previous.mission_toml) != previous.mission_sha256:
        raise StateError(f"{path}: the mission does not match its digest: the state is damaged")
    resumed = parse_mission(loads_toml(previous.mission_toml, source, StateError), source)
    try:
        accept_mission(resumed, cfg, source)
    except ArithmeticError as exc:
        raise StateError(f"{source}: cannot be checked ({exc})") from None
    if any(i >= len(resumed.waypoint) for i in previous.reached):
        raise StateError(f"{path}: a reached stop is not the mission's: the state is damaged")
    if not -1 <= previous.waypoint < len(resumed.waypoint):
        raise StateError(
            f"{path}: waypoint {previous.waypoint} is not one of the mission's "
            f"{len(resumed.waypoint)}: the state is damaged"
        )
    return resumed


def _announce_link(link: FloatLink) -> None:
    zc = link.cfg.zenoh
    where = ", ".join([*(f"listen {e}" for e in zc.listen), *(f"connect {e}" for e in zc.connect)])
    print(
        f"seabotd: zenoh {zc.mode} as {link.prefix} ({where or 'default endpoints'}; "
        f"multicast scouting {'on' if zc.multicast_scouting else 'off'}; commands "
        f"{'signed with ' + str(link.cfg.commands.key_file) if link.key else 'refused: no key'})",
        file=sys.stderr,
    )


def _with_arguments(cfg: Config, args: argparse.Namespace) -> Config:
    """The configuration with the command line's overrides, validated again."""
    data = cfg.model_dump()
    if args.float_id is not None:
        data["float_id"] = args.float_id
    if args.zenoh or args.connect or args.listen:
        data["zenoh"]["enabled"] = True
    if args.connect:
        data["zenoh"]["connect"] = tuple(args.connect)
    if args.listen:
        data["zenoh"]["listen"] = tuple(args.listen)
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error("command line", exc)) from None


MT_COUNTER_MAX = 2**32 - 1
"""Iridium MT counters are 32-bit (docs/iridium.md)."""


def _key_and_counter(
    key_file: str | None, counter_file: str | None, section: str, max_counter: int = 2**63 - 1
) -> tuple[bytes | None, CounterStore]:
    """A key file and its counter file (a KeyFileError when the key is unreadable, a
    SeabotError when the counter file is)."""
    from seabotd.keys import load_key, world_readable
    from seabotd.net.link import CounterStore

    key = None
    if key_file is not None:
        path = Path(key_file)
        key = load_key(path)
        if world_readable(path):
            print(
                f"seabotd: warning: {path}: anyone on this machine can read the key (chmod 600)",
                file=sys.stderr,
            )
        if counter_file is None:
            print(
                f"seabotd: warning: {section} key_file without counter_file: the counter is "
                "kept in memory only, and a command signed before a restart can be replayed "
                "after it",
                file=sys.stderr,
            )
    store = CounterStore(Path(counter_file) if counter_file is not None else None, max_counter)
    return key, store


def _failed(result: RunResult | None, code: int) -> int:
    """After the log and the summary: the cause when the mission did not run as planned."""
    if result is not None and result.sleeping_until is not None:
        from seabotd.daemon import SLEEP_CUT_DELAY_S

        print(
            f"seabotd: asleep until {result.sleeping_until.isoformat()}: the power board "
            f"cuts the power in {SLEEP_CUT_DELAY_S} s and wakes the float then",
            file=sys.stderr,
        )
        return code
    if result is not None and result.failure is None and result.warnings:
        print(
            f"seabotd: mission ran as planned; warnings at the end: {result.warnings}",
            file=sys.stderr,
        )
    if result is None or result.failure is None:
        return code
    print(f"seabotd: mission failed: {result.failure}", file=sys.stderr)
    return EXIT_FAILED if code == EXIT_OK else code


STOP_SIGNALS = tuple(STOPPED_HOW)
"""Signals that stop the daemon as cleanly as Ctrl-C: SIGTERM (how systemd stops the
service), SIGHUP (the ssh session that started it dropped), SIGQUIT, SIGUSR1, SIGUSR2
and SIGALRM; exit 128 + the signal."""


STOP_AGAIN_S = 5.0
"""A second stop signal within this of the first does not cut the clean stop short (the
piston's safe set point is written then); a later one does: a Ctrl-C then interrupts
whatever runs, another stop signal cancels again."""


def _how(signum: int) -> str:
    return "interrupted" if signum == signal.SIGINT else STOPPED_HOW.get(signum, "terminated")


async def _stoppable(main: Callable[[], Any], stopped: list[int]) -> Any:
    """Run `main`, cancelling it cleanly on a stop signal (`STOP_SIGNALS`, and Ctrl-C
    unless it was ignored at start)."""
    loop = asyncio.get_running_loop()
    task = asyncio.current_task()
    assert task is not None
    first_s: list[float] = []

    def stop(signum: int, frame: FrameType | None = None) -> None:
        # A Python-level handler, not the loop's add_signal_handler: that one only
        # notes the signal for the loop to dispatch later, and a signal that came as
        # `main` returned was dropped with the handler, unseen (exit 0 for a
        # SIGTERM). Here it is in `stopped` before the next bytecode runs.
        stopped.append(signum)
        now = time.monotonic()
        if first_s and now - first_s[0] < STOP_AGAIN_S:
            return  # the clean stop is under way (cancelled again, its piston-out was cut)
        if first_s and signum == signal.SIGINT:
            raise KeyboardInterrupt
        first_s[:] = [now]
        loop.call_soon_threadsafe(task.cancel)

    watched = list(stop_signals())
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:  # a background job's is
        watched.append(signal.SIGINT)
    previous = {signum: signal.signal(signum, stop) for signum in watched}
    if _deferred:  # it came while the loop started, before these handlers
        stop(_deferred.pop(0))
    try:
        return await main()
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)


def _execute(
    factory: Callable[[], asyncio.AbstractEventLoop] | None, main: Callable[[], Any]
) -> tuple[int, Any]:
    from seabotd.drivers.piston import SAFE_STATE

    stopped: list[int] = []
    _deferred.clear()
    _deferring[0] = True
    SAFE_STATE.clear()
    try:
        with asyncio.Runner(loop_factory=factory) as runner:
            result = runner.run(_stoppable(main, stopped))
        _deferring[0] = False
        if stopped:  # it came as the work finished: too late to cancel it, said all the same
            _deferred[:0] = stopped[:1]
        if _deferred:  # it came while the loop shut down, the work done and closed
            _decide()
            return _deferred_stop(), result
        return EXIT_OK, result
    except (KeyboardInterrupt, asyncio.CancelledError):
        _decide()
        how = _how(stopped[0]) if stopped else "interrupted"
        if not SAFE_STATE:  # no piston task ran: nothing was driven
            piston = "piston not driven"
        elif SAFE_STATE[0] == "sent out":
            piston = "piston sent out"
        else:  # said as it is: the board's own watchdog is what surfaces the float now
            piston = f"piston {SAFE_STATE[0]}, its board's watchdog surfaces the float"
        print(f"seabotd: {how}; {piston}, log closed", file=sys.stderr)
        return (128 + stopped[0] if stopped else EXIT_INTERRUPTED), None
    except BaseException as exc:
        # A SeabotError, else an OSError (an I/O error, a full disk): no traceback either.
        err: Exception | None = _first_error(exc, SeabotError) or _first_error(exc, OSError)
        if err is None:
            raise
        return _fail(str(err), EXIT_FAILED), None
    finally:
        _deferring[0] = False


def _run_hardware(
    cfg: Config,
    mission: Mission | None,
    args: argparse.Namespace,
    log: bool,
    keys: tuple[bytes | None, CounterStore, bytes | None, CounterStore],
    kept: _Kept,
    spool: Spool | None,
) -> int:
    from seabotd.daemon import run_missions
    from seabotd.hardware import float_hardware

    try:
        hardware = float_hardware(cfg)
    except SeabotError as exc:
        return _fail(str(exc), EXIT_FAILED)
    from seabotd.notify import SystemdNotifier

    logs: list[Path] = []

    def log_path_for(m: Mission) -> Path | None:
        if not log:
            return None
        logs.append(_log_path(args.log_dir, cfg.float_id, datetime.now(UTC)))
        return logs[-1]

    notifier = SystemdNotifier()  # systemd's NOTIFY_SOCKET, if it started us
    code, results = _execute(
        None,
        lambda: run_missions(
            cfg,
            mission,
            hardware=hardware,
            log_path_for=log_path_for,
            notifier=notifier,
            key=keys[0],
            counters=keys[1],
            iridium_key=keys[2],
            iridium_counters=keys[3],
            link_ready=_announce_link,
            state=kept.file,
            resume=kept.resume,
            latched=kept.latched,
            spool=spool,
            serve=args.serve,
        ),
    )
    _print_logs(logs)
    return _failed(results[-1] if results else None, code)


def _print_logs(logs: list[Path]) -> None:
    """Every MCAP file written (a run rotates into several), whatever stopped it."""
    from seabotd.logfiles import run_files

    for first in logs:
        for path in run_files(first):
            try:
                empty = path.stat().st_size == 0
            except OSError:
                continue
            if not empty:  # a log that could not start (a full disk) was never written
                print(f"mcap: {path}")


class _Terminated(BaseException):
    """A stop signal outside a running mission (which has its own, clean, handler)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


_deferring = [False]
"""A stop signal is not raised now but deferred: while the daemon's modules are
imported (an import may swallow or rewrap what is raised in it) and while `_execute`'s
loop runs (a loop swallows what its callbacks raise), the daemon would not stop."""
_deferred: list[int] = []
"""Stop signals deferred: acted on by `_signals_held`'s end, by `_stoppable` once it has
its own handlers, or once the loop is done."""


@contextmanager
def _signals_held() -> Iterator[None]:
    """Stop signals held inside, then raised (`_Terminated`) if one came; Ctrl-C too,
    then raised as KeyboardInterrupt (inside an import, pydantic's class creation
    rewrapped it: "RuntimeError: Error calling __set_name__", exit 1)."""
    _deferred.clear()
    _deferring[0] = True
    interrupted: list[int] = []
    sigint = None
    if (
        threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGINT) is signal.default_int_handler
    ):
        sigint = signal.signal(signal.SIGINT, lambda signum, frame: interrupted.append(signum))
    try:
        yield
    finally:
        _deferring[0] = False
        if sigint is not None:
            signal.signal(signal.SIGINT, sigint)
    if interrupted and not _deferred:
        raise KeyboardInterrupt
    if _deferred:
        signum = _deferred[0]
        _deferred.clear()
        raise _Terminated(signum)


_decided = [False]
"""The run's status is decided by a stop signal (its line printed or about to be): a
later stop signal or Ctrl-C changes nothing (a SIGHUP after the 'terminated' line once
gave 'hung up' and exit 129, the run already stopped cleanly on SIGTERM)."""


def _decide() -> None:
    _decided[0] = True
    if (
        threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGINT) is signal.default_int_handler
    ):
        signal.signal(signal.SIGINT, _after_decided)


def _after_decided(signum: int, frame: FrameType | None) -> None:
    """Ctrl-C once the status is decided: nothing left to interrupt."""


def _undecide() -> None:
    """Forget a decided status (a run in-process, a test, is over)."""
    _decided[0] = False
    if signal.getsignal(signal.SIGINT) is _after_decided:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    if _decided[0]:
        return
    if _deferring[0]:
        _deferred.append(signum)
        return
    raise _Terminated(signum)


def _deferred_stop() -> int:
    """Say which deferred signal stopped the daemon; its exit status."""
    signum = _deferred[0]
    _deferred.clear()
    print(f"seabotd: {_how(signum)}", file=sys.stderr)
    return 128 + signum


@contextmanager
def _sigterm_raises() -> Iterator[None]:
    """Inside, a stop signal raises `_Terminated` (only the main thread may set handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.signal(signum, _raise_terminated) for signum in stop_signals()}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            if _decided[0] and handler in (None, signal.SIG_DFL):
                # Decided: the default action would kill the exit with another status.
                signal.signal(signum, signal.SIG_IGN)
            else:
                signal.signal(signum, signal.SIG_DFL if handler is None else handler)


def main(argv: Sequence[str] | None = None, exiting: bool = False) -> int:
    """The whole command line; Ctrl-C or SIGTERM at any moment gives one line, 130 or 143.
    `exiting`: the process ends when this returns (the entry point): once a stop signal
    decided the status, Ctrl-C stays a no-op (else it is given back to Python)."""
    note_ignored_signals()
    _decided[0] = False
    try:
        with _sigterm_raises():
            return _main(argv)
    except KeyboardInterrupt:
        print("seabotd: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except _Terminated as stop:
        print(f"seabotd: {STOPPED_HOW.get(stop.signum, 'terminated')}", file=sys.stderr)
        return 128 + stop.signum
    except BrokenPipeError:
        # The reader went away (`seabotd mission check F | head -1`): nothing left to say
        # to it, and no verdict either: 141 (128 + SIGPIPE), as a tool killed by the
        # pipe gives, never 0 (a script with pipefail would read "fits").
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    finally:
        if not exiting:  # called in-process (a test): leave nothing behind
            _undecide()


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["design"]:
        from seabotd.design.cli import design_main

        return design_main(argv[1:])
    if argv[:1] == ["probe"]:
        from seabotd.probe import probe_main

        return probe_main(argv[1:])
    if argv[:2] == ["calibrate", "imu"]:
        from seabotd.calibrate import calibrate_imu_main

        return calibrate_imu_main(argv[2:])
    if argv[:1] == ["calibrate"]:
        print("seabotd: error: calibrate what? (seabotd calibrate imu)", file=sys.stderr)
        return EXIT_USAGE
    if argv[:1] == ["iridium"]:
        from seabotd.iridium.shore import iridium_main

        return iridium_main(argv[1:])
    if argv[:1] == ["log"]:
        from seabotd.logtools import log_main

        return log_main(argv[1:])
    if argv[:1] == ["shore"]:
        from seabotd.shore import shore_main

        return shore_main(argv[1:])
    if argv[:2] == ["mission", "import"]:
        from seabotd.mission.import_cli import mission_import_main

        return mission_import_main(argv[2:])
    if argv[:2] == ["mission", "check"]:
        from seabotd.design.cli import mission_check_main

        return mission_check_main(argv[2:])
    if argv[:1] == ["mission"]:
        print("seabotd: error: mission what? (seabotd mission check|import)", file=sys.stderr)
        return EXIT_USAGE
    args = build_parser().parse_args(argv)
    console = logging.StreamHandler()
    console.addFilter(quiet_foxglove)
    logging.basicConfig(  # a no-op where logging is set up already (a test's runner)
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
        handlers=[console],
    )
    with _signals_held():
        _preload()
    return run(args)


def _preload() -> None:
    """Import the daemon's modules at once, with stop signals held (`_signals_held`):
    imported later, inside `run`, a signal could land in an import, which may swallow
    or rewrap it."""
    import seabotd.daemon
    import seabotd.hardware
    import seabotd.keys
    import seabotd.logfiles
    import seabotd.mission.spool
    import seabotd.net.link
    import seabotd.notify
    import seabotd.sim.hardware  # noqa: F401


def quiet_foxglove(record: logging.LogRecord) -> bool:
    """Leave out foxglove-sdk's warnings: a failed write (a full disk) is one that quotes
    a Python traceback, and the recorder reports that failure itself, in one line."""
    return not record.name.startswith("foxglove") or record.levelno >= logging.ERROR

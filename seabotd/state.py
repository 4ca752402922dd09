"""The float's persisted progress (`--state-dir`, docs/architecture.md "State").

One JSON file, `state.json`, rewritten atomically (a temporary file beside it, fsync,
rename, fsync of the directory) so that a power cut leaves either the old or the new
state, never half of one. It holds the mission being run (its text and its hash), its
UTC start, whether it is done, the EKF's V0 and chi with their variances, the latched
emergency and, in simulation, the simulated world. After a crash, `kill -9` or a power
cut, the daemon started again with the same mission resumes it on its UTC schedule with
a warm EKF; a mission marked done is not dived again; a latched emergency survives any
restart until an authenticated command clears it.

`encode`/`decode` are pure; `StateFile` does the I/O.
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import hashlib
import json
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime
from pathlib import Path
from typing import Any

from seabotd.bus import Bus
from seabotd.errors import SeabotError
from seabotd.estimation.depth import SURFACE_MAX_PA, surface_pressure_pa
from seabotd.files import read_capped, write_atomic
from seabotd.messages import (
    DepthEstimate,
    DepthSetpoint,
    PistonState,
    PressureSample,
    SafetyStatus,
)

_log = logging.getLogger("seabotd.state")

STATE_VERSION = 1
STATE_FILE = "state.json"
MAX_STATE_BYTES = 4 * 1024 * 1024


SURFACE_MIN_PA = 50_000.0
"""The lowest surface pressure a state may carry (a lake at 5 500 m of altitude)."""


class StateError(SeabotError):
    """The state file cannot be read or written."""


def mission_digest(text: str) -> str:
    """The hash that tells whether a restart runs the same mission."""
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class FloatState:
    origin_sha256: str = ""
    """The hash of the mission as it was given (`mission_digest(format_mission(m))`,
    before its start was resolved): how a restart knows it is asked the same mission."""
    mission_sha256: str = ""
    mission_toml: str = ""
    start_utc: str = ""
    """The mission's UTC start, resolved (a mission starting "now" started then)."""
    done: bool = False
    waypoint: int = -1
    phase: str = ""
    utc: str = ""
    """When this state was written (simulated UTC in simulation)."""
    v0_m3: float = math.nan
    chi_m2: float = math.nan
    v0_var_m6: float = math.nan
    chi_var_m4: float = math.nan
    emergency: str = ""
    """The latched emergency's reason ('' when none)."""
    aborted: str = ""
    """Why safety gave this mission up ('' when it did not): a restart surfaces at once."""
    asleep_until: str = ""
    """The UTC the float asked the power board to wake it at ('' when not asleep)."""
    piston_ticks: int = -1
    """The piston board's count (-1: unknown)."""
    surface_pa: float = math.nan
    pre_dive_passed: bool = True
    """The mission passed its pre-dive checks (False from its start until they pass): a
    restart before that checks it again instead of resuming it blind. True in a state
    that does not say (written before the checks existed)."""
    hull_p0_pa: float = math.nan
    hull_t0_k: float = math.nan
    """The hull's gas-law reference (pressure, temperature inside), taken at the first
    reading: kept across restarts so that a leak before one is not absorbed by it."""
    """The surface pressure the depth is measured from (a restart under water cannot
    measure it again)."""
    world: dict[str, Any] = field(default_factory=dict)
    """The simulated world at `utc` (empty on the float)."""
    reached: list[int] = field(default_factory=list)
    """The stops (waypoint indices) the mission has reached: a restart after the last
    one, on the way up, still knows the mission ran as planned."""
    skipped: int = 0
    """How many first stops were over when the mission was taken up late: skipped, not
    missed, after a restart too."""
    failure: str = ""
    """How the mission that ran to its end failed ('' when it ran as planned, or has not
    ended): asked again, it is not dived again, and says so with exit 1."""

    @property
    def warm(self) -> bool:
        """The EKF's estimates are there to start from."""
        values = (self.v0_m3, self.chi_m2, self.v0_var_m6, self.chi_var_m4)
        return all(math.isfinite(v) for v in values) and self.v0_var_m6 > 0 < self.chi_var_m4

    def with_(self, **changes: Any) -> FloatState:
        return replace(self, **changes)


def encode(state: FloatState) -> bytes:
    data = {"version": STATE_VERSION, **asdict(state)}
    clean = {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in data.items()
    }
    return json.dumps(clean, indent=1, allow_nan=False).encode()


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


def decode(raw: bytes, source: str) -> FloatState:
    try:
        # NaN and Infinity are not JSON (the state writes null for a number not known).
        data = json.loads(raw, parse_constant=_no_constant)
    except (ValueError, UnicodeDecodeError):
        raise StateError(f"{source}: not JSON: the state is damaged") from None
    if not isinstance(data, dict) or data.get("version") != STATE_VERSION:
        raise StateError(f"{source}: not a state file of version {STATE_VERSION}")
    kwargs: dict[str, Any] = {}
    defaults = FloatState()
    for name in asdict(defaults):
        if name not in data:
            continue
        value, default = data[name], getattr(defaults, name)
        if isinstance(default, float):
            if value is None:
                value = math.nan
            if type(value) not in (int, float):
                raise StateError(f"{source}: {name} is not a number")
            value = float(value)
        elif type(value) is not type(default):
            raise StateError(f"{source}: {name} is not a {type(default).__name__}")
        kwargs[name] = value
    reached = kwargs.get("reached", [])
    if not all(type(i) is int and i >= 0 for i in reached):
        raise StateError(f"{source}: reached is not a list of waypoint indices")
    if kwargs.get("skipped", 0) < 0:
        raise StateError(f"{source}: skipped is negative")
    surface_pa = kwargs.get("surface_pa", math.nan)
    if math.isfinite(surface_pa) and not SURFACE_MIN_PA <= surface_pa <= SURFACE_MAX_PA:
        # Depths would be measured from it: a restart must not resume on a wrong one.
        raise StateError(
            f"{source}: surface_pa {surface_pa:g} Pa is no surface pressure "
            f"({SURFACE_MIN_PA:g}..{SURFACE_MAX_PA:g} Pa): the state is damaged"
        )
    return FloatState(**kwargs)


LOCK_FILE = "lock"


class StateFile:
    """`state.json` in a state directory."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.path = directory / STATE_FILE
        self._lock_fd: int | None = None

    def lock(self) -> str | None:
        """Hold the directory for this process (an exclusive `flock` on `lock` in it,
        released when the process ends, however it ends): two daemons on one state
        would command one piston board. Why not (another holds it), or None. A lock file
        that cannot be made (a full disk) is warned of, not fatal."""
        if self._lock_fd is not None:
            return None
        path = self.directory / LOCK_FILE
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            _log.warning("%s: cannot lock the state (%s): going on", path, exc.strerror or exc)
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = ""
            with contextlib.suppress(OSError, ValueError):
                holder = f" (pid {int(os.pread(fd, 32, 0).split()[0])})"
            os.close(fd)
            return f"--state-dir {self.directory}: another seabotd runs on it{holder}"
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd
        return None

    def problem(self) -> str | None:
        """Why the directory cannot hold the state, or None."""
        if self.directory.exists() and not self.directory.is_dir():
            return f"--state-dir {self.directory}: not a directory"
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            return f"--state-dir {self.directory}: cannot create it: {exc.strerror or exc}"
        if not self.directory.is_dir():
            return f"--state-dir {self.directory}: not a directory"
        if not os.access(self.directory, os.W_OK | os.X_OK):
            return f"--state-dir {self.directory}: not writable"
        return None

    @property
    def read_only(self) -> bool:
        """The directory is there and readable, but cannot be written (a card that
        the kernel remounted read-only): a state in it can be taken up, not kept."""
        return (
            self.directory.is_dir()
            and os.access(self.directory, os.R_OK | os.X_OK)
            and not os.access(self.directory, os.W_OK)
        )

    def set_aside(self) -> Path | None:
        """Rename a damaged state out of the way (`state.json.damaged`, then `-2`...),
        kept for a post-mortem; where it went, or None when it cannot be moved."""
        for n in range(1, 1000):
            aside = self.path.with_name(f"{self.path.name}.damaged" + ("" if n == 1 else f"-{n}"))
            if aside.exists() or aside.is_symlink():
                continue
            try:
                os.rename(self.path, aside)
            except OSError:
                return None
            return aside
        return None

    def load(self) -> FloatState | None:
        """The state, None when there is none yet; StateError when it is damaged."""
        if not self.path.exists() and not self.path.is_symlink():
            return None
        # Read as the spool reads: a FIFO there must not hang the start for ever.
        raw = read_capped(self.path, MAX_STATE_BYTES, "a state file", StateError, True)
        return decode(raw, str(self.path))

    def save(self, state: FloatState) -> None:
        """Replace the state atomically (synced before and after the rename)."""
        try:
            write_atomic(self.path, encode(state), sync_dir=True)
        except OSError as exc:
            raise StateError(f"{self.path}: cannot write: {exc.strerror or exc}") from None


CHECKPOINT_S = 1.0
"""The state is written about this often in loop time..."""
CHECKPOINT_WALL_S = 0.2
"""...and never more often than this in wall time (a simulation at --speed max)."""


class StateKeeper:
    """Keeps `state.json` current while missions run."""

    def __init__(
        self,
        file: StateFile,
        state: FloatState,
        utc_now: Callable[[], datetime],
        snapshot: Callable[[], dict[str, Any]] | None = None,
        rho_g: float = 1025.0 * 9.81,
    ) -> None:
        self.rho_g = rho_g
        self._resuming = bool(state.mission_toml) and not state.done
        self.file = file
        self.state = state
        self._utc_now = utc_now
        self._snapshot = snapshot
        self.saves = 0
        self.write_error = ""
        """Why the last write failed ('' once one succeeds again)."""

    def _utc(self) -> str:
        return self._utc_now().isoformat().replace("+00:00", "Z")

    def save(self, **changes: Any) -> None:
        """Apply `changes` and write the state. A write that fails (a full disk, a
        read-only or vanished directory) is logged once per run of failures and never
        raised: the float's control must not stop for it; the state in memory stays
        current and the next write tries again."""
        world = self._snapshot() if self._snapshot is not None else {}
        self.state = self.state.with_(utc=self._utc(), world=world, **changes)
        try:
            self.file.save(self.state)
        except StateError as exc:
            if not self.write_error:
                _log.error("%s (the float goes on; a restart would find an older state)", exc)
            self.write_error = str(exc)
            return
        if self.write_error:
            _log.warning("%s: written again", self.file.path)
        self.write_error = ""
        self.saves += 1

    def begin(self, origin_sha256: str, mission_toml: str, start: datetime) -> None:
        """A mission starts (or resumes): written before it dives."""
        self.save(
            origin_sha256=origin_sha256,
            mission_sha256=mission_digest(mission_toml),
            mission_toml=mission_toml,
            start_utc=start.isoformat().replace("+00:00", "Z"),
            done=False,
            failure="",
            # A new mission starts before its first waypoint: a kill before its first
            # checkpoint resumed it 'waypoint -1, surfacing', the last mission's.
            waypoint=self.state.waypoint if self._resuming else -1,
            phase=self.state.phase if self._resuming else "",
            aborted=self.state.aborted if self._resuming else "",
            pre_dive_passed=self.state.pre_dive_passed if self._resuming else False,
            reached=self.state.reached if self._resuming else [],
            skipped=self.state.skipped if self._resuming else 0,
        )

    @property
    def resuming(self) -> bool:
        """The mission about to run is the unfinished one of the state."""
        return self._resuming

    def resume_aborted(self) -> str:
        """Why safety aborted the mission being resumed ('' when it did not)."""
        return self.state.aborted if self._resuming else ""

    def resume_surface_pa(self) -> float:
        """The surface pressure to take a dive up with (NaN: not a resumed dive)."""
        return self.state.surface_pa if self._resuming else math.nan

    def hull_reference(self) -> tuple[float, float] | None:
        """The gas-law reference of the hull kept in the state (None: none yet)."""
        p0, t0 = self.state.hull_p0_pa, self.state.hull_t0_k
        return (p0, t0) if math.isfinite(p0) and math.isfinite(t0) and t0 > 0 else None

    def keep_hull_reference(self, reference: tuple[float, float]) -> None:
        self.save(hull_p0_pa=reference[0], hull_t0_k=reference[1])

    def resume_reached(self) -> set[int]:
        """The stops the resumed mission had reached (none for a new mission)."""
        return set(self.state.reached) if self._resuming else set()

    def resume_skipped(self) -> int:
        """The first stops the resumed mission skipped, joined late (0 for a new one)."""
        return self.state.skipped if self._resuming else 0

    def skipped_stops(self, count: int) -> None:
        self.save(skipped=count)

    def reached_stop(self, waypoint: int) -> None:
        """A stop is reached: written at once (a kill on the way up must not forget it)."""
        if waypoint not in self.state.reached:
            self.save(reached=sorted({*self.state.reached, waypoint}))

    def resume_ticks(self) -> int | None:
        """The piston count to find the board at (None: not a resumed dive)."""
        ticks = self.state.piston_ticks
        return ticks if self._resuming and ticks >= 0 else None

    def resumed(self) -> None:
        """The resumed mission has started: a later mission starts afresh."""
        self._resuming = False

    def finish(self, failure: str | None = None) -> None:
        """The mission ended (as planned, recalled, replaced or by an emergency:
        `failure`, None when it ran as planned)."""
        self.save(done=True, failure=failure or "")

    def refused(self) -> None:
        """The mission was refused before its dive: it never began, so a restart asked
        the same mission checks it afresh (it is neither resumed nor "run already")."""
        self.save(origin_sha256="", mission_sha256="", mission_toml="", start_utc="", done=True)

    def observe(
        self,
        estimate: DepthEstimate | None,
        safety: SafetyStatus | None,
        setpoint: DepthSetpoint | None,
        sample: PressureSample | None = None,
        piston: PistonState | None = None,
    ) -> dict[str, Any]:
        """The changes the latest messages bring (pure)."""
        changes: dict[str, Any] = {}
        if estimate is not None and estimate.valid:
            if sample is not None and sample.valid and abs(sample.time_s - estimate.time_s) < 0.5:
                changes["surface_pa"] = surface_pressure_pa(
                    sample.pressure_pa, estimate.depth_m, self.rho_g
                )
            changes.update(
                v0_m3=estimate.v0_m3,
                chi_m2=estimate.chi_m2,
                v0_var_m6=estimate.v0_var_m6,
                chi_var_m4=estimate.chi_var_m4,
            )
        if safety is not None:
            changes["emergency"] = safety.reason if safety.emergency else ""
            if safety.action == "abort":
                changes["aborted"] = safety.reason
        if setpoint is not None:
            changes.update(waypoint=setpoint.waypoint, phase=setpoint.phase)
        if piston is not None:
            changes["piston_ticks"] = piston.position_ticks
        return changes

    async def run(self, bus: Bus) -> None:
        """Write the state every `CHECKPOINT_S` (at most every `CHECKPOINT_WALL_S` of
        wall time); a write that fails is logged once per failure, never fatal."""
        last_wall = -math.inf
        while True:
            await asyncio.sleep(CHECKPOINT_S)
            wall = time.monotonic()
            if wall - last_wall < CHECKPOINT_WALL_S:
                continue
            last_wall = wall
            changes = self.observe(
                bus.latest(DepthEstimate),
                bus.latest(SafetyStatus),
                bus.latest(DepthSetpoint),
                bus.latest(PressureSample),
                bus.latest(PistonState),
            )
            self.save(**changes)

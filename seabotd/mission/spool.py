"""The mission spool (docs/mission.md "The spool"): missions dropped in a directory.

A mission is a `*.toml` file moved into the spool directory atomically (written
elsewhere, or as a dotfile or `*.tmp`, then renamed: those are ignored). Within two seconds
the daemon checks it with the same acceptance as `seabotd mission check` and answers with
`<name>.result.json` beside it: `{"accepted": true, "warnings": [...], ...}` or
`{"accepted": false, "errors": [...]}`. An accepted mission is queued: it replaces the
current one at the next safe point (the surface), or, waiting before it began, runs
after it. When it starts it moves to `running/`,
when it has ended to `done/` (its result file with it, saying how it ended), so a
restart never dives it again (an unfinished one is resumed from the state directory,
`seabotd.state`).
A refused one stays where it is, with its answer, and is not read again. A file is
read once it has not changed between two scans (a second apart), so one copied straight
in is read whole.
A mission accepted from Zenoh or Iridium is kept here too (`keep_upload`), as
`upload-<seq>-<source>.toml`, so that a restart does not lose the queue.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import re
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

from seabotd.config import MAX_FILE_BYTES, Config, read_toml
from seabotd.errors import MissionError, SeabotError
from seabotd.files import read_capped, write_atomic
from seabotd.mission.model import Mission, format_mission, parse_mission
from seabotd.net.link import MissionDesk

if TYPE_CHECKING:
    from seabotd.state import FloatState

_log = logging.getLogger("seabotd.spool")
SCAN_S = 1.0
RESULT_SUFFIX = ".result.json"
UPLOAD_PREFIX = "upload-"
_UPLOAD = re.compile(r"upload-(\d{6})-")


def _digest(path: Path) -> str | None:
    """The digest a run of the mission in `path` keeps in the state (as given), or None
    when it cannot be read."""
    from seabotd.state import mission_digest

    try:
        data = read_toml(path, MissionError, regular_only=True)
        return mission_digest(format_mission(parse_mission(data, str(path))))
    except Exception:  # unreadable now: judged as before
        return None


def _write_json(path: Path, data: dict[str, Any]) -> None:
    write_atomic(path, json.dumps(data, indent=1) + "\n", public=True)


class Spool:
    def __init__(self, directory: Path, cfg: Config, desk: MissionDesk) -> None:
        self.directory = directory
        self.cfg = cfg
        self.desk = desk
        self.running_dir = directory / "running"
        self.done_dir = directory / "done"
        self._files: dict[int, Path] = {}
        self._queued: set[str] = set()
        self._settling: dict[str, tuple[int, int]] = {}
        """(size, mtime) of each new file at the scan before: one is read only once it
        has not changed between two scans (a `cp` or `scp` straight into the spool is
        read whole, not half written and refused for good)."""
        self._lock = threading.Lock()  # scan and keep_upload run in threads
        self._stopping = threading.Event()
        desk.keep = self.keep_upload

    def problem(self) -> str | None:
        """Why the spool cannot be used, or None (it is created when missing)."""
        try:
            for d in (self.directory, self.running_dir, self.done_dir):
                d.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            return f"spool {self.directory}: cannot create it: {exc.strerror or exc}"
        if not os.access(self.directory, os.W_OK | os.X_OK):
            return f"spool {self.directory}: not writable"
        return None

    def finish_interrupted(
        self,
        resumed: bool,
        failure: str | bool | None = False,
        state: FloatState | None = None,
    ) -> None:
        """At start: a mission left in `running/` by a crash is resumed from the state
        (`resumed`) or was over: then it goes to `done/`, never dived again, its result
        saying how it ended: `failure` (None: as planned) once a resumed run of it is
        over; else, when the state (`state`, as the last process left it) is of that
        mission and says it ended, as it says; when the state is of another mission
        (killed between the move to `running/` and its start), it had not begun: it goes
        back to the spool, queued again; otherwise a restart interrupted it."""
        if resumed:
            return
        why = (
            "interrupted by a restart (not resumed: it had ended, or not begun, or the "
            "state could not be taken up)"
        )
        for path in sorted(self.running_dir.glob("*.toml")):
            ended: dict[str, Any] | None = (
                None if failure is False else {"ok": failure is None, "failure": failure}
            )
            if ended is None and state is not None:
                digest = _digest(path)
                if digest is not None and digest == state.origin_sha256 and state.done:
                    ended = {"ok": not state.failure, "failure": state.failure or None}
                elif digest is not None and digest != state.origin_sha256:
                    self._move(path, self.directory)
                    _log.warning("spool: %s had not begun at the restart: queued again", path.name)
                    continue
            done = self._move(path, self.done_dir)
            result_path = done.with_name(done.name + RESULT_SUFFIX)
            try:
                result = json.loads(result_path.read_text())
                if "ended" not in result or ended is not None:
                    result["ended"] = ended or {"ok": False, "failure": why}
                    _write_json(result_path, result)
            except (OSError, ValueError) as exc:
                _log.error("spool: cannot record how %s ended: %s", done.name, exc)

    def _move(self, path: Path, to: Path) -> Path:
        """`path` and its result into `to`, under a name of its own there: a mission
        dropped again under an earlier one's name (`a.toml`, then `a.toml` again) is
        kept as `a-2.toml` beside the first, whose record it overwrote."""
        target = to / path.name
        n = 1
        while target.exists() or target.with_name(target.name + RESULT_SUFFIX).exists():
            n += 1
            target = to / f"{path.stem}-{n}{path.suffix}"
        with contextlib.suppress(FileNotFoundError):
            os.replace(path, target)
        result = path.with_name(path.name + RESULT_SUFFIX)
        with contextlib.suppress(FileNotFoundError):
            os.replace(result, target.with_name(target.name + RESULT_SUFFIX))
        return target

    def _check(self, path: Path) -> tuple[Mission | None, dict[str, Any]]:
        from seabotd.mission.accept import accept_mission, unchecked

        if path.is_symlink():
            # Only the spool's own files: a link reads a file from anywhere (its first
            # line quoted back in the answer) and leaves the file it names behind.
            errors = [f"{path}: not a regular file (a symbolic link): move the file itself in"]
            return None, {"file": path.name, "accepted": False, "errors": errors}
        try:
            data = read_toml(path, MissionError, regular_only=True)  # a FIFO never blocks
            mission = parse_mission(data, str(path))
            warnings = accept_mission(mission, self.cfg, path.name)
        except SeabotError as exc:
            return None, {"file": path.name, "accepted": False, "errors": str(exc).split("; ")}
        except Exception as exc:  # refused, said: never a spool that stops
            reason = unchecked(path.name, exc)
            return None, {"file": path.name, "accepted": False, "errors": [reason]}
        return mission, {
            "file": path.name,
            "accepted": True,
            "warnings": warnings,
            "waypoints": len(mission.waypoint),
            "duration_s": mission.duration_s,
        }

    def keep_upload(self, mission: Mission, source: str) -> Path:
        """Keep a mission accepted from Zenoh or Iridium (`source`, as `zenoh-17`) as a
        spool file, answered accepted, so that a restart queues it again; it then moves
        to `running/` and `done/` as any spooled mission. The caller queues it. Blocking:
        a thread."""
        with self._lock:
            seq = 1 + max(
                (
                    int(m.group(1))
                    for d in (self.directory, self.running_dir, self.done_dir)
                    for p in d.glob(UPLOAD_PREFIX + "*.toml")
                    if (m := _UPLOAD.match(p.name))
                ),
                default=0,
            )
            name = f"{UPLOAD_PREFIX}{seq:06d}-{source}.toml"
            path = self.directory / name
            # Its answer first, then the mission: the scan never sees it unanswered.
            _write_json(
                path.with_name(name + RESULT_SUFFIX),
                {
                    "file": name,
                    "accepted": True,
                    "waypoints": len(mission.waypoint),
                    "duration_s": mission.duration_s,
                    "source": source,
                },
            )
            write_atomic(path, format_mission(mission), public=True)
            self._queued.add(name)
            self._files[id(mission)] = path
        _log.warning("spool: %s kept as %s", source, name)
        return path

    def scan(self) -> None:
        """Answer every new mission file; queue the accepted ones (blocking: a thread).

        The lock is held for the bookkeeping only, never while a mission is checked (a
        second or two for a long one): the loop's `started`, which takes it, stalled the
        daemon for 14 s behind eight long missions. A stop (`stop()`) ends the scan
        between two files, never waiting for the rest to be checked."""
        for path in sorted(self.directory.glob("*.toml")):
            if self._stopping.is_set():
                return
            with self._lock:
                if not self._due(path):
                    continue
            mission, result = self._check(path)
            with self._lock:
                self._answer(path, mission, result)

    def stop(self) -> None:
        """The daemon stops: a scan in a thread ends at its next file."""
        self._stopping.set()

    def _due(self, path: Path) -> bool:
        """`path` is a new mission file, unchanged since the scan before: to check now."""
        name = path.name
        if name.startswith(".") or name in self._queued:
            return False
        result_path = path.with_name(name + RESULT_SUFFIX)
        if result_path.exists():
            try:
                answered = json.loads(
                    read_capped(result_path, MAX_FILE_BYTES, "a result", ValueError, True)
                )
            except (OSError, ValueError):
                answered = {}
            if not answered.get("accepted"):
                return False  # refused: not read again
        try:
            st = path.stat()
        except OSError:
            return False  # gone meanwhile, or a link to nothing: not a mission yet
        if self._settling.get(name) != (st.st_size, st.st_mtime_ns):
            self._settling[name] = (st.st_size, st.st_mtime_ns)
            return False  # new, or still being written: read at the next scan
        del self._settling[name]
        return True

    def _answer(self, path: Path, mission: Mission | None, result: dict[str, Any]) -> None:
        name = path.name
        try:
            _write_json(path.with_name(name + RESULT_SUFFIX), result)
        except OSError as exc:
            _log.error("spool: cannot answer %s: %s", name, exc)
            return
        self._queued.add(name)
        if mission is None:
            _log.warning("spool: %s refused: %s", name, "; ".join(result["errors"]))
            return
        _log.warning("spool: %s accepted (%d waypoints)", name, len(mission.waypoint))
        self._files[id(mission)] = path
        self.desk.add(mission)

    def started(self, mission: Mission) -> None:
        path = self._files.get(id(mission))
        if path is not None:
            with self._lock:
                self._files[id(mission)] = self._move(path, self.running_dir)
                # Its name is free again: a mission dropped in under it is a new one
                # (it was never read, nor answered).
                self._queued.discard(path.name)

    def ended(self, mission: Mission, failure: str | None = None) -> None:
        """`mission` is over: to `done/`, its result file saying how it ended
        (`"ended": {"ok": ..., "failure": ...}`: refused before the dive, an emergency...)."""
        path = self._files.pop(id(mission), None)
        if path is None:
            return
        done = self._move(path, self.done_dir)
        result_path = done.with_name(done.name + RESULT_SUFFIX)
        try:
            result = json.loads(result_path.read_text())
            result["ended"] = {"ok": failure is None, "failure": failure}
            _write_json(result_path, result)
        except (OSError, ValueError) as exc:
            _log.error("spool: cannot record how %s ended: %s", done.name, exc)

    def owns(self, mission: Mission) -> bool:
        return id(mission) in self._files

    async def run(self) -> None:
        try:
            while True:
                try:
                    await asyncio.to_thread(self.scan)
                except OSError as exc:
                    _log.error("spool %s: %s", self.directory, exc)
                except Exception:  # one file's surprise must never end the spool for good
                    _log.exception("spool %s: scan failed", self.directory)
                await asyncio.sleep(SCAN_S)
        finally:
            self.stop()  # a scan still in its thread ends at its next file

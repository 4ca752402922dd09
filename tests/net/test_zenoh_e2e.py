"""The float and the shore in separate processes over Zenoh on 127.0.0.1 (multicast
scouting off): telemetry, liveliness, queryables, signed commands, uploads, ten floats."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import jsonschema

from seabotd.keys import write_new_key
from seabotd.net.commands import make_body, sign
from seabotd.shore import _message_types, session_config
from seabotd.topics import json_schema

REPO = Path(__file__).resolve().parents[2]
SEABOTD = [sys.executable, "-m", "seabotd.cli"]
SHORT = REPO / "config" / "missions" / "default.toml"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(predicate: Callable[[], Any], timeout_s: float, what: str) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


class Shore:
    """A router process, floats as processes, and a client session in this process."""

    def __init__(self, tmp: Path) -> None:
        import zenoh

        self.tmp = tmp
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.key_file = tmp / "float.key"
        self.key = write_new_key(self.key_file)
        self.config = tmp / "float.toml"
        self.config.write_text(
            '[zenoh]\nmulticast_scouting = false\nmode = "peer"\n'
            f'[commands]\nkey_file = "{self.key_file}"\ncounter_file = "{tmp / "counter"}"\n'
        )
        self.procs: list[subprocess.Popen[str]] = []
        self.router = self.spawn([*SEABOTD, "shore", "router", "--listen", self.endpoint])
        self.session = wait_for(self._open, 10, "the router")
        self.zenoh = zenoh

    def _open(self) -> Any:
        try:
            return self.zenoh_open()
        except Exception:
            return None

    def zenoh_open(self) -> Any:
        import zenoh

        return zenoh.open(session_config("client", [self.endpoint]))

    def spawn(self, argv: list[str]) -> subprocess.Popen[str]:
        proc = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=self.tmp
        )
        self.procs.append(proc)
        return proc

    def float(self, fid: str, *extra: str, speed: str = "20") -> subprocess.Popen[str]:
        return self.spawn(
            [
                *SEABOTD,
                "--sim",
                "--speed",
                speed,
                "--no-log",
                "--no-progress",
                "--config",
                str(self.config),
                "--float-id",
                fid,
                "--connect",
                self.endpoint,
                "--mission",
                str(SHORT),
                *extra,
            ]
        )

    def get(self, key: str, payload: bytes | None = None, timeout: float = 5.0) -> list[Any]:
        out = []
        replies = self.session.get(
            key,
            payload=payload,
            target=self.zenoh.QueryTarget.ALL,
            consolidation=self.zenoh.ConsolidationMode.NONE,
            timeout=timeout,
        )
        for reply in replies:
            if reply.ok is not None:
                out.append(json.loads(reply.ok.payload.to_bytes()))
        return out

    def state(self, fid: str) -> dict[str, Any] | None:
        got = self.get(f"seabot/{fid}/state", timeout=2.0)
        return got[0] if got else None

    def command(self, fid: str, payload: bytes, where: str = "command") -> dict[str, Any]:
        got = self.get(f"seabot/{fid}/{where}", payload, timeout=20.0)
        assert len(got) == 1, got
        result: dict[str, Any] = got[0]
        return result

    def signed(self, fid: str, counter: int, command: str, **fields: Any) -> bytes:
        return sign(self.key, make_body(fid, counter, command, **fields))

    def close(self) -> None:
        self.session.close()
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_every_topic_arrives_as_valid_json_and_the_queryables_answer(shore: Shore) -> None:
    received: dict[str, list[bytes]] = {}
    sub = shore.session.declare_subscriber(
        "seabot/f1/**",
        lambda s: received.setdefault(str(s.key_expr), []).append(s.payload.to_bytes()),
    )
    shore.float("f1")
    kinds = _message_types()
    expected = {
        f"seabot/f1/{t}"
        for t in kinds
        # Not in this mission: commands, thrusters and navigation (a goto), Iridium
        # (surface waypoints).
        if t not in ("operator_command", "thruster_command", "iridium_session", "navigation")
    }
    wait_for(lambda: expected <= set(received), 30, "every topic")
    for key, payloads in received.items():
        schema = json_schema(kinds[key.split("/", 2)[2]])
        for prop in schema["properties"].values():
            if prop["type"] == "number":  # documented: null when not finite
                prop["type"] = ["number", "null"]
        for payload in payloads:
            jsonschema.validate(json.loads(payload), schema)
    sub.undeclare()

    alive = [str(r.ok.key_expr) for r in shore.session.liveliness().get("seabot/*/alive")]
    assert alive == ["seabot/f1/alive"]
    state = shore.state("f1")
    assert state is not None and state["float_id"] == "f1"
    assert {"depth_estimate", "safety_status", "battery_state"} <= set(state["topics"])
    (config,) = shore.get("seabot/f1/config")
    assert config["float_id"] == "f1"
    assert config["commands"]["key_file"] == "<hidden>"
    assert str(shore.key_file) not in json.dumps(config)
    (mission,) = shore.get("seabot/f1/mission")
    assert len(mission["mission"]["waypoint"]) == 2
    assert mission["phase"] in ("dive", "waiting")


def test_signed_surface_brings_the_float_up_and_forgeries_change_nothing(shore: Shore) -> None:
    proc = shore.float("f1")

    def below_1_m() -> bool:
        state = shore.state("f1")
        # A state answered before the first estimate has no depth_estimate yet.
        estimate = state["topics"].get("depth_estimate") if state is not None else None
        return estimate is not None and estimate["depth_m"] > 1.0

    wait_for(below_1_m, 60, "the float below 1 m")
    forged = [
        b"surface",
        json.dumps(make_body("f1", 10**15, "surface")).encode(),  # unsigned
        sign(b"k" * 32, make_body("f1", 10**15, "surface")),  # wrong key
        shore.signed("f2", 10**15, "surface"),  # another float's
    ]
    for payload in forged:
        answer = shore.command("f1", payload)
        assert answer["accepted"] is False, answer
    assert shore.command("f1", shore.signed("f1", 100, "ping"))["accepted"] is True
    replay = shore.command("f1", shore.signed("f1", 100, "surface"))
    assert replay["accepted"] is False and replay["reason"].startswith("replayed")
    time.sleep(2.0)
    state = shore.state("f1")
    assert state is not None
    assert state["topics"]["depth_setpoint"]["phase"] == "dive"
    assert "operator_command" not in state["topics"]

    answer = shore.command("f1", shore.signed("f1", 101, "surface"))
    assert answer["accepted"] is True, answer
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "mission failed: surfaced on operator command" in err
    assert (shore.tmp / "counter").read_text().strip() == "101"


def test_abort_latches_an_emergency_that_clears_only_at_the_surface(shore: Shore) -> None:
    shore.float("f1")

    def safety() -> dict[str, Any]:
        state = shore.state("f1")
        assert state is not None
        result: dict[str, Any] = state["topics"]["safety_status"]
        return result

    # Its first state may come before its first safety status.
    wait_for(
        lambda: (shore.state("f1") or {}).get("topics", {}).get("safety_status"), 30, "the float"
    )
    early = shore.command("f1", shore.signed("f1", 1, "clear-emergency"))
    assert early["accepted"] is False and early["reason"] == "no emergency to clear"
    assert shore.command("f1", shore.signed("f1", 2, "abort"))["accepted"] is True
    wait_for(lambda: safety()["emergency"], 10, "the emergency")
    assert safety()["reason"] == "operator abort"
    if not safety()["surfaced"]:
        too_soon = shore.command("f1", shore.signed("f1", 3, "clear-emergency"))
        assert too_soon["accepted"] is False and "surface" in too_soon["reason"]
    wait_for(lambda: safety()["surfaced"], 60, "the float known at the surface")
    assert shore.command("f1", shore.signed("f1", 4, "clear-emergency"))["accepted"] is True
    wait_for(lambda: not safety()["emergency"], 10, "the emergency cleared")


def test_an_uploaded_mission_runs_after_the_current_one(shore: Shore, tmp_path: Path) -> None:
    upload = tmp_path / "next.toml"
    upload.write_text('version = 1\nstart = "now"\n[[waypoint]]\ndepth_m = 3.0\nduration_s = 600\n')
    bad = tmp_path / "bad.toml"
    bad.write_text('version = 1\nstart = "now"\n[[waypoint]]\ndepth_m = 300.0\nduration_s = 60\n')
    proc = shore.float("f1", speed="50")
    wait_for(lambda: shore.state("f1"), 30, "the float")
    refused = shore.command(
        "f1", shore.signed("f1", 1, "mission", mission=bad.read_text()), where="mission/put"
    )
    assert refused["accepted"] is False and "depth_m" in refused["reason"], refused
    accepted = shore.command(
        "f1", shore.signed("f1", 2, "mission", mission=upload.read_text()), where="mission/put"
    )
    assert accepted["accepted"] is True and accepted["queued"] is True, accepted
    # A mission on the command key is refused: uploads have their own key expression.
    assert (
        shore.command("f1", shore.signed("f1", 3, "mission", mission=upload.read_text()))[
            "accepted"
        ]
        is False
    )
    assert shore.command("f1", shore.signed("f1", 4, "surface"))["accepted"] is True
    wait_for(
        lambda: (
            (m := shore.get("seabot/f1/mission", timeout=2.0))
            and len(m[0]["mission"]["waypoint"]) == 1
            and m[0]["phase"] == "dive"
        ),
        120,
        "the uploaded mission diving",
    )
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 143 and "seabotd: terminated" in err, err


def test_ten_floats_through_one_router_are_all_watched(shore: Shore) -> None:
    ids = [f"float{n:02d}" for n in range(10)]
    for fid in ids:
        shore.float(fid, speed="50")

    def watched() -> list[dict[str, Any]] | None:
        out = subprocess.run(
            [*SEABOTD, "shore", "watch", "--once", "--json", "--connect", shore.endpoint],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert out.returncode == 0, out.stderr
        rows: list[dict[str, Any]] = json.loads(out.stdout)
        ok = [r for r in rows if r["depth_m"] is not None]
        return rows if len(ok) == len(ids) else None

    rows = wait_for(watched, 90, "ten floats with their depths")
    assert [r["float_id"] for r in rows] == ids
    for row in rows:
        assert row["phase"] in ("dive", "waiting", "surface")
        assert -1.0 < row["depth_m"] < 10.0


def test_the_float_keeps_publishing_when_the_router_restarts(shore: Shore) -> None:
    shore.float("f1")
    wait_for(lambda: shore.state("f1"), 30, "the float")
    shore.session.close()
    shore.router.send_signal(signal.SIGTERM)
    shore.router.wait(timeout=20)
    time.sleep(2.0)
    shore.router = shore.spawn([*SEABOTD, "shore", "router", "--listen", shore.endpoint])
    shore.session = wait_for(shore._open, 10, "the router again")
    state = wait_for(lambda: shore.state("f1"), 30, "the float after the restart")
    assert state["float_id"] == "f1"


def test_a_signed_sleep_is_taken_at_the_surface_and_a_bad_one_refused(shore: Shore) -> None:
    """`sleep UNTIL` over Zenoh: queued while the float dives, taken at the end of its
    mission at the surface through the power board (exit 0, "asleep until"); a wake-up
    time in the past or without a zone is refused and changes nothing."""
    proc = shore.float("f1", speed="50")
    state = wait_for(lambda: shore.state("f1"), 30, "the float's state")
    now = datetime.fromisoformat(state["utc"])
    past = shore.command("f1", shore.signed("f1", 1, "sleep", until="2001-01-01T00:00:00Z"))
    assert past["accepted"] is False and "outside" in past["reason"], past
    naive = shore.command("f1", shore.signed("f1", 2, "sleep", until="2031-01-01T00:00:00"))
    assert naive["accepted"] is False and "no UTC offset" in naive["reason"], naive
    until = (now + timedelta(hours=2)).replace(microsecond=0)
    answer = shore.command(
        "f1", shore.signed("f1", 3, "sleep", until=until.isoformat().replace("+00:00", "Z"))
    )
    assert answer["accepted"] is True and answer["queued"] is True, answer
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert f"asleep until {until.isoformat()}" in err

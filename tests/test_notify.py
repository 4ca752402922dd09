"""systemd's notify protocol: READY once the required devices answered, WATCHDOG only
while the control and safety loops are alive, STOPPING at the end; never a failure."""

from __future__ import annotations

import asyncio
import os
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from seabotd.config import Config
from seabotd.daemon import RunResult, _feed_systemd, run_daemon
from seabotd.mission.model import parse_mission
from seabotd.notify import SystemdNotifier
from tests.conftest import RunVirtual

MISSION = parse_mission(
    {"version": 1, "start": "now", "waypoint": [{"depth_m": 1.0, "duration_s": 400}]}
)


@pytest.fixture
def listener(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.setblocking(False)
    yield path, sock
    sock.close()


def received(sock: socket.socket) -> list[str]:
    out = []
    while True:
        try:
            out.append(sock.recv(4096).decode())
        except BlockingIOError:
            return out


async def drain(sock: socket.socket, into: list[str]) -> None:
    while True:
        into += received(sock)
        await asyncio.sleep(1.0)


def test_a_supervisor_that_does_not_read_never_blocks(
    listener: tuple[str, socket.socket], caplog: pytest.LogCaptureFixture
) -> None:
    path, sock = listener
    notifier = SystemdNotifier({"NOTIFY_SOCKET": path})
    sent = [notifier.watchdog() for _ in range(100)]  # nobody reads: the queue fills
    assert sent[0] and not sent[-1]
    assert len(received(sock)) == sent.count(True) < 100
    assert len([r for r in caplog.records if "cannot notify systemd" in r.message]) == 1


def test_without_notify_socket_nothing_is_sent() -> None:
    notifier = SystemdNotifier({})
    assert not notifier.enabled and notifier.watchdog_period_s() is None
    assert notifier.ready("x") is False and notifier.watchdog() is False


def test_watchdog_period_is_ours_only(listener: tuple[str, socket.socket]) -> None:
    path, _ = listener
    env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "30000000", "WATCHDOG_PID": str(os.getpid())}
    assert SystemdNotifier(env).watchdog_period_s() == 30.0
    assert SystemdNotifier({**env, "WATCHDOG_PID": "1"}).watchdog_period_s() is None
    assert SystemdNotifier({**env, "WATCHDOG_USEC": "0"}).watchdog_period_s() is None


def test_a_dead_socket_is_logged_once_never_raised(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    notifier = SystemdNotifier({"NOTIFY_SOCKET": str(tmp_path / "gone.sock")})
    assert notifier.ready("x") is False and notifier.watchdog() is False
    assert len([r for r in caplog.records if "cannot notify systemd" in r.message]) == 1


def test_a_run_says_ready_feeds_the_watchdog_and_says_stopping(
    run_virtual: RunVirtual, listener: tuple[str, socket.socket]
) -> None:
    path, sock = listener
    notifier = SystemdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "10000000"})
    messages: list[str] = []

    async def scenario() -> RunResult:
        # Read as systemd does, while the daemon runs (the socket queues ten datagrams).
        reader = asyncio.create_task(drain(sock, messages))
        try:
            return await run_daemon(Config(), MISSION, notifier=notifier)
        finally:
            reader.cancel()

    result = run_virtual(scenario())
    assert result.failure is None
    messages += received(sock)
    ready = [i for i, m in enumerate(messages) if m.startswith("READY=1")]
    assert len(ready) == 1 and messages[0].startswith("STATUS=preflight")
    feeds = [m for m in messages if m == "WATCHDOG=1"]
    # every 5 s (half of WatchdogSec) over the whole run
    assert len(feeds) == pytest.approx(result.sim_time_s / 5.0, abs=2)
    assert messages[-1] == "STOPPING=1"


def test_a_refused_dive_is_never_ready(
    run_virtual: RunVirtual, listener: tuple[str, socket.socket]
) -> None:
    path, sock = listener
    cfg = Config.model_validate(
        {
            "safety": {"preflight_s": 2.0},
            "sim": {"faults": [{"device": "piston", "kind": "off", "start_s": 0.0}]},
        }
    )
    result = run_virtual(
        run_daemon(cfg, MISSION, notifier=SystemdNotifier({"NOTIFY_SOCKET": path}))
    )
    assert result.failure is not None
    messages = received(sock)
    assert not any(m.startswith("READY=1") for m in messages)
    assert messages[-1].startswith("STATUS=refusing to dive: piston on sim-i2c at 0x38")


def test_no_watchdog_while_the_loops_are_stalled(
    run_virtual: RunVirtual, listener: tuple[str, socket.socket]
) -> None:
    path, sock = listener
    notifier = SystemdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"})
    alive = [True]

    async def scenario() -> None:
        task = asyncio.create_task(_feed_systemd(notifier, lambda: alive[0]))
        await asyncio.sleep(10.0)  # 10 feeds (every 1 s)
        alive[0] = False
        await asyncio.sleep(10.0)  # none: systemd kills and restarts the daemon
        task.cancel()

    run_virtual(scenario())
    assert received(sock) == ["WATCHDOG=1"] * 10


def test_missions_one_after_another_say_stopping_once_and_feed_through_the_last_session(
    run_virtual: RunVirtual, listener: tuple[str, socket.socket]
) -> None:
    """A float that runs missions back to back (or serves) is one service: READY once it
    first is, STOPPING only when it stops, and the watchdog fed through the Iridium
    session that ends a mission (the tasks still run then)."""
    from seabotd.daemon import run_missions

    path, sock = listener
    notifier = SystemdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "10000000"})
    messages: list[str] = []
    surface_then_dive = parse_mission(
        {
            "version": 1,
            "start": "now",
            "waypoint": [{"depth_m": 0.0, "duration_s": 300}, {"depth_m": 2.0, "duration_s": 600}],
        }
    )

    async def scenario() -> list[RunResult]:
        reader = asyncio.create_task(drain(sock, messages))
        try:
            return await run_missions(Config(), surface_then_dive, notifier=notifier)
        finally:
            reader.cancel()

    (result,) = run_virtual(scenario())
    assert result.failure is None
    messages += received(sock)
    assert messages.count("STOPPING=1") == 1 and messages[-1] == "STOPPING=1"
    feeds = [m for m in messages if m == "WATCHDOG=1"]
    # The end of mission's session (about 20 s) is inside the run: fed all along.
    assert len(feeds) == pytest.approx(result.sim_time_s / 5.0, abs=2)


def test_ready_waits_for_the_zenoh_session(
    run_virtual: RunVirtual, listener: tuple[str, socket.socket]
) -> None:
    """READY=1 once devices, state and Zenoh are up: the session (a peer on loopback,
    no scouting) is open when systemd hears READY."""
    from seabotd.daemon import run_missions
    from seabotd.net.link import FloatLink

    path, _ = listener
    links: list[FloatLink] = []
    at_ready: list[bool] = []

    class Watching(SystemdNotifier):
        def ready(self, status: str) -> bool:
            at_ready.append(bool(links) and links[0].connected.is_set())
            return super().ready(status)

    cfg = Config.model_validate(
        {
            "zenoh": {
                "enabled": True,
                "mode": "peer",
                "multicast_scouting": False,
                "listen": ["tcp/127.0.0.1:0"],
            }
        }
    )
    notifier = Watching({"NOTIFY_SOCKET": path})
    short = parse_mission({"version": 1, "waypoint": [{"depth_m": 0.0, "duration_s": 60}]})
    (result,) = run_virtual(run_missions(cfg, short, notifier=notifier, link_ready=links.append))
    assert result.failure is None
    assert at_ready == [True]


def test_ready_goes_out_without_a_zenoh_session_that_cannot_open(
    run_virtual: RunVirtual, listener: tuple[str, socket.socket], caplog: pytest.LogCaptureFixture
) -> None:
    """A client with no router to reach: the float does not wait for the network for
    more than ZENOH_READY_WAIT_S; it says so and goes on (the session is retried)."""
    from seabotd.daemon import ZENOH_READY_WAIT_S, run_missions

    path, _ = listener
    with socket.socket() as closed:  # a port nobody listens on
        closed.bind(("127.0.0.1", 0))
        port = closed.getsockname()[1]
    cfg = Config.model_validate(
        {
            "zenoh": {
                "enabled": True,
                "mode": "client",
                "multicast_scouting": False,
                "connect": [f"tcp/127.0.0.1:{port}"],
                "reopen_s": 1.0,
            }
        }
    )
    messages: list[str] = []
    notifier = SystemdNotifier({"NOTIFY_SOCKET": path})
    short = parse_mission({"version": 1, "waypoint": [{"depth_m": 0.0, "duration_s": 60}]})
    (result,) = run_virtual(run_missions(cfg, short, notifier=notifier))
    messages += received(listener[1])
    assert result.failure is None
    assert any(m.startswith("READY=1") for m in messages)
    assert f"zenoh session not open after {ZENOH_READY_WAIT_S:g} s" in caplog.text

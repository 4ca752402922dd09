"""`seabotd shore record` and `seabotd shore foxglove` against a simulated float."""

from __future__ import annotations

import base64
import json
import os
import signal
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from tests.net.test_zenoh_e2e import SEABOTD, Shore, free_port, wait_for


def _record(shore: Shore, tmp_path: Path, stop: signal.Signals) -> tuple[int, str, Path]:
    """`shore record` of one float for 4 s, then `stop`: (exit status, stdout, file)."""
    out = tmp_path / "shore-logs"
    recorder = shore.spawn([*SEABOTD, "shore", "record", str(out), "--connect", shore.endpoint])
    shore.float("f1")
    wait_for(lambda: shore.state("f1"), 30, "the float")
    time.sleep(4.0)
    recorder.send_signal(stop)
    stdout, _ = recorder.communicate(timeout=20)
    (path,) = out.glob("shore-*.mcap")
    return recorder.returncode, stdout, path


def test_record_writes_everything_received_into_a_valid_mcap(shore: Shore, tmp_path: Path) -> None:
    code, stdout, path = _record(shore, tmp_path, signal.SIGTERM)
    assert code == 0
    assert f"mcap: {path}" in stdout
    with path.open("rb") as f:
        reader = make_reader(f)
        topics = {}
        for schema, channel, message in reader.iter_messages():
            topics.setdefault(channel.topic, 0)
            topics[channel.topic] += 1
            if channel.topic == "seabot/f1/depth_estimate":
                assert schema is not None and schema.encoding == "jsonschema"
                assert "depth_m" in json.loads(message.data)
    assert topics.get("seabot/f1/depth_estimate", 0) >= 4
    assert topics.get("seabot/f1/safety_status", 0) >= 2


def test_record_killed_keeps_what_it_received_a_second_before(shore: Shore, tmp_path: Path) -> None:
    """kill -9 (or the laptop's power) lost everything: the file is flushed each second."""
    from seabotd.logread import load

    _, _, path = _record(shore, tmp_path, signal.SIGKILL)
    contents = load(path, report=lambda _: None)
    estimates = [m for m in contents.messages if m[0] == "seabot/f1/depth_estimate"]
    assert len(estimates) >= 2, contents.topics


def _ws_frames(sock: socket.socket) -> Iterator[tuple[int, bytes]]:
    """Server frames (unmasked) of a WebSocket: (opcode, payload)."""
    buf = b""

    def need(n: int) -> bytes:
        nonlocal buf
        while len(buf) < n:
            chunk = sock.recv(65536)
            if not chunk:
                raise ConnectionError("closed")
            buf += chunk
        data, buf = buf[:n], buf[n:]
        return data

    while True:
        head = need(2)
        opcode, length = head[0] & 0x0F, head[1] & 0x7F
        if length == 126:
            length = int.from_bytes(need(2), "big")
        elif length == 127:
            length = int.from_bytes(need(8), "big")
        yield opcode, need(length)


def test_foxglove_advertises_every_float_topic_and_a_location(shore: Shore) -> None:
    port = free_port()
    server = shore.spawn(
        [*SEABOTD, "shore", "foxglove", "--connect", shore.endpoint, "--port", str(port)]
    )
    shore.float("f1")
    wait_for(lambda: shore.state("f1"), 30, "the float")

    def connect() -> socket.socket | None:
        try:
            return socket.create_connection(("127.0.0.1", port), timeout=5)
        except OSError:
            return None

    sock = wait_for(connect, 20, "the Foxglove server")
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(
        (
            f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
            "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
        ).encode()
    )
    response = b""
    while b"\r\n\r\n" not in response:
        response += sock.recv(1)
    assert response.startswith(b"HTTP/1.1 101"), response
    topics: set[str] = set()
    ops: list[str] = []
    deadline = time.monotonic() + 30
    for opcode, payload in _ws_frames(sock):
        if opcode == 1:
            message: dict[str, Any] = json.loads(payload)
            ops.append(message["op"])
            if message["op"] == "advertise":
                topics |= {c["topic"] for c in message["channels"]}
        if {"seabot/f1/depth_estimate", "seabot/f1/location"} <= topics:
            break
        assert time.monotonic() < deadline, (ops, topics)
    assert ops[0] == "serverInfo"
    sock.close()
    server.send_signal(signal.SIGTERM)
    server.wait(timeout=20)
    assert server.returncode == 0

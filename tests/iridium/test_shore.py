"""`seabotd iridium` as the shore runs it: encode MT messages, decode MO telemetry from hex,
an .sbd file, a RockBLOCK webhook or an Iridium e-mail, keep a GeoJSON track, and say
what is wrong with bad input in one line."""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime
from email.message import EmailMessage
from pathlib import Path
from typing import Any

import pytest

from seabotd.iridium.codec import (
    Abort,
    ClearEmergency,
    Command,
    MtCommand,
    NewMission,
    NewStart,
    Phase,
    SetParameters,
    SleepUntil,
    Surface,
    Telemetry,
    decode_mt,
    encode_mt,
    encode_telemetry,
)
from seabotd.iridium.shore import iridium_main, load_key
from seabotd.mission.model import load_mission

REPO = Path(__file__).resolve().parents[2]
MISSIONS = REPO / "config" / "missions"
KEY = bytes(range(16))

FIX = Telemetry(
    time=datetime(2024, 6, 1, 8, 30, tzinfo=UTC),
    lat_deg=48.1983,
    lon_deg=-3.0168,
    fix_quality=1,
    phase=Phase.SURFACE,
    waypoint=6,
    pack_v=(12.48, 12.47, math.nan, 12.49),
    internal_pressure_pa=61230.0,
    internal_temperature_c=21.5,
    humidity_pct=34.2,
    depth_m=0.0,
    max_depth_m=25.03,
    stops_done=7,
    last_mt_counter=7,
)
NO_FIX = Telemetry(time=datetime(2024, 6, 1, 9, tzinfo=UTC), phase=Phase.DIVE, depth_m=12.0)


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "seabot1.key"
    path.write_text("# seabot1\n" + KEY.hex() + "\n")
    return path


def strict_json(text: str) -> Any:
    def refuse(name: str) -> None:
        raise AssertionError(f"{name} in JSON")

    return json.loads(text, parse_constant=refuse)


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = iridium_main(argv)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def ok(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    status, out, err = run(argv, capsys)
    assert status == 0, err
    assert "error" not in err
    return out


# -- encoding --------------------------------------------------------------------------------


def test_encode_mission_prints_hex_and_writes_the_sbd_file(
    tmp_path: Path, key_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mission_path = MISSIONS / "guerledan-loop.toml"
    out_file = tmp_path / "mission.sbd"
    argv = ["encode-mission", str(mission_path), "--key-file", str(key_file)]
    status, out, err = run([*argv, "--counter", "8", "--out", str(out_file)], capsys)
    assert status == 0
    message = bytes.fromhex(out.strip())
    assert out == message.hex() + "\n"
    assert out_file.read_bytes() == message
    assert len(message) == 57 and "57 of 270 bytes" in err
    assert decode_mt(message, KEY, 7) == MtCommand(8, NewMission(load_mission(mission_path)))


def test_encode_mission_checks_against_the_given_config(
    tmp_path: Path, key_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "shallow.toml"
    config.write_text("[mission]\nmax_depth_m = 20.0\n")
    argv = ["encode-mission", str(MISSIONS / "guerledan-loop.toml"), "--key-file", str(key_file)]
    ok([*argv, "--counter", "1"], capsys)  # the reference float takes 25 m
    status, out, err = run([*argv, "--counter", "1", "--config", str(config)], capsys)
    assert (status, out) == (2, "")
    assert err.count("\n") == 1 and err.startswith("seabotd: error: ")
    assert "beyond the configured limit of 20 m" in err


COMMANDS: list[tuple[list[str], Command]] = [
    (["surface"], Surface()),
    (["abort"], Abort()),
    (["clear-emergency"], ClearEmergency()),
    (["start", "now"], NewStart("now")),
    (["start", "2024-06-01T08:00:00Z"], NewStart(datetime(2024, 6, 1, 8, tzinfo=UTC))),
    (["sleep", "2024-06-02T00:00:00Z"], SleepUntil(datetime(2024, 6, 2, tzinfo=UTC))),
    (
        ["set", "safety.max_humidity_pct=60", "iridium.idle_period_s=3600"],
        SetParameters((("safety.max_humidity_pct", 60.0), ("iridium.idle_period_s", 3600.0))),
    ),
]


@pytest.mark.parametrize(("words", "command"), COMMANDS, ids=lambda c: str(c))
def test_encode_command(
    words: list[str],
    command: Command,
    tmp_path: Path,
    key_file: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out_file = tmp_path / "command.sbd"
    argv = ["encode-command", *words, "--key-file", str(key_file), "--counter", "31"]
    out = ok([*argv, "--out", str(out_file)], capsys)
    message = bytes.fromhex(out.strip())
    assert out_file.read_bytes() == message
    assert message == encode_mt(command, KEY, 31)
    assert decode_mt(message, KEY, 30) == MtCommand(31, command)


def test_load_key(key_file: Path) -> None:
    assert load_key(key_file) == KEY


# -- decoding --------------------------------------------------------------------------------


def test_decode_hex_reads_like_a_report(capsys: pytest.CaptureFixture[str]) -> None:
    out = ok(["decode", encode_telemetry(FIX).hex()], capsys)
    assert "MO telemetry, 44 bytes" in out
    assert "time:      2024-06-01T08:30:00Z" in out
    assert "position:  48.1983000, -3.0168000 (fix quality 1)" in out
    assert "phase:     surface, waypoint 6, 7 stops done" in out
    assert "batteries: 12.480 V 12.470 V unknown 12.490 V" in out
    assert "deepest since the last message 25.03 m" in out
    assert "last accepted counter 7" in out


def test_decode_json_is_strict(capsys: pytest.CaptureFixture[str]) -> None:
    out = ok(["decode", encode_telemetry(NO_FIX).hex().upper(), "--json"], capsys)
    data = strict_json(out)
    assert data["size_bytes"] == 44
    assert data["time"] == "2024-06-01T09:00:00Z"
    assert data["lat_deg"] is None and data["lon_deg"] is None
    assert data["pack_v"] == [None] * 4 and data["humidity_pct"] is None
    assert data["waypoint"] is None
    assert (data["phase"], data["depth_m"], data["safety"]) == ("dive", 12.0, "nominal")
    assert "iridium" not in data


def test_decode_an_sbd_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "300234010123450_000012.sbd"
    path.write_bytes(encode_telemetry(FIX))
    data = strict_json(ok(["decode", str(path), "--json"], capsys))
    assert (data["lat_deg"], data["lon_deg"]) == (48.1983, -3.0168)


def webhook(tmp_path: Path, t: Telemetry, **extra: Any) -> Path:
    body = {
        "imei": "300234010123450",
        "serial": 12345,
        "momsn": 12,
        "transmit_time": "24-06-01 08:30:05",
        "iridium_latitude": 48.2,
        "iridium_longitude": -3.0,
        "iridium_cep": 4.0,
        "data": encode_telemetry(t).hex(),
        **extra,
    }
    path = tmp_path / "webhook.json"
    path.write_text(json.dumps(body))
    return path


def test_decode_a_rockblock_webhook(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = webhook(tmp_path, FIX, momsn="12", iridium_cep="4")  # form fields come as text
    data = strict_json(ok(["decode", "--webhook", str(path), "--json"], capsys))
    assert data["iridium"] == {
        "imei": "300234010123450",
        "momsn": 12,
        "transmit_time": "2024-06-01T08:30:05Z",
        "iridium_latitude": 48.2,
        "iridium_longitude": -3.0,
        "iridium_cep": 4.0,
    }
    assert data["stops_done"] == 7
    out = ok(["decode", "--webhook", str(path)], capsys)
    assert "imei 300234010123450" in out and "momsn 12" in out


def sbd_email(tmp_path: Path, payload: bytes | None, name: str = "mail.eml") -> Path:
    message = EmailMessage()
    message["From"] = "sbdservice@sbd.iridium.com"
    message["To"] = "shore@example.org"
    message["Subject"] = "SBD Msg From Unit: 300234010123450"
    message.set_content(
        "MOMSN: 12\n"
        "MTMSN: 0\n"
        "Time of Session (UTC): Sat Jun  1 08:30:05 2024\n"
        "Session Status: 00 - Transfer OK\n"
        "Message Size (bytes): 44\n\n"
        "Unit Location: Lat = 48.19771 Long = -3.01312\n"
        "CEPradius = 3\n"
    )
    if payload is not None:
        message.add_attachment(
            payload,
            maintype="application",
            subtype="x-zip-compressed",
            filename="300234010123450_000012.sbd",
        )
    path = tmp_path / name
    path.write_bytes(message.as_bytes())
    return path


def test_decode_an_iridium_email(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = sbd_email(tmp_path, encode_telemetry(FIX))
    data = strict_json(ok(["decode", "--email", str(path), "--json"], capsys))
    assert data["iridium"] == {
        "imei": "300234010123450",
        "momsn": 12,
        "transmit_time": "2024-06-01T08:30:05Z",
        "iridium_latitude": 48.19771,
        "iridium_longitude": -3.01312,
        "iridium_cep": 3.0,
    }
    assert data["max_depth_m"] == 25.03 and data["phase"] == "surface"


def features(path: Path) -> list[dict[str, Any]]:
    collection = strict_json(path.read_text())
    assert collection["type"] == "FeatureCollection"
    result: list[dict[str, Any]] = collection["features"]
    return result


def test_track_is_created_then_appended(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    track = tmp_path / "track.geojson"
    ok(["decode", encode_telemetry(FIX).hex(), "--track", str(track)], capsys)
    moved = Telemetry(time=datetime(2024, 6, 1, 12, tzinfo=UTC), lat_deg=48.25, lon_deg=-2.75)
    ok(["decode", "--webhook", str(webhook(tmp_path, moved)), "--track", str(track)], capsys)
    first, second = features(track)
    assert first["type"] == "Feature"
    assert first["geometry"] == {"type": "Point", "coordinates": [-3.0168, 48.1983]}
    assert first["properties"]["time"] == "2024-06-01T08:30:00Z"
    assert first["properties"]["position_source"] == "gnss"
    assert second["geometry"]["coordinates"] == [-2.75, 48.25]
    assert second["properties"]["iridium"]["momsn"] == 12
    assert sorted(p.name for p in tmp_path.iterdir()) == ["track.geojson", "webhook.json"]


def test_without_a_fix_the_track_takes_the_iridium_position(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    track = tmp_path / "track.geojson"
    mail = sbd_email(tmp_path, encode_telemetry(NO_FIX))
    ok(["decode", "--email", str(mail), "--track", str(track)], capsys)
    (feature,) = features(track)
    assert feature["geometry"]["coordinates"] == [-3.01312, 48.19771]
    assert feature["properties"]["position_source"] == "iridium"
    assert feature["properties"]["lat_deg"] is None


def test_without_any_position_the_track_is_unchanged(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    track = tmp_path / "track.geojson"
    status, out, err = run(
        ["decode", encode_telemetry(NO_FIX).hex(), "--track", str(track)], capsys
    )
    assert status == 0 and "phase:     dive" in out
    assert "no position" in err and not track.exists()


def test_help(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run(["--help"], capsys)
    assert status == 0 and "encode-mission" in out and "decode" in out


# -- bad input: one line, exit 2 -------------------------------------------------------------


@pytest.fixture
def bad_files(tmp_path: Path) -> dict[str, Path]:
    files = {
        "short.key": tmp_path / "short.key",
        "odd.key": tmp_path / "odd.key",
        "empty.sbd": tmp_path / "empty.sbd",
        "short.sbd": tmp_path / "short.sbd",
        "mt.sbd": tmp_path / "mt.sbd",
        "big.sbd": tmp_path / "big.sbd",
        "bad.json": tmp_path / "bad.json",
        "list.json": tmp_path / "list.json",
        "nodata.json": tmp_path / "nodata.json",
        "badhex.json": tmp_path / "badhex.json",
        "nan.json": tmp_path / "nan.json",
        "bad.geojson": tmp_path / "bad.geojson",
        "deep.toml": tmp_path / "deep.toml",
        "inexact.toml": tmp_path / "inexact.toml",
        "bad-config.toml": tmp_path / "bad-config.toml",
    }
    files["short.key"].write_text("00" * 15)
    files["odd.key"].write_text("0" * 33)
    files["empty.sbd"].write_bytes(b"")
    files["short.sbd"].write_bytes(encode_telemetry(FIX)[:43])
    files["mt.sbd"].write_bytes(encode_mt(Surface(), KEY, 1))
    files["big.sbd"].write_bytes(bytes(341))
    files["bad.json"].write_text("{not json")
    files["list.json"].write_text("[1, 2]")
    files["nodata.json"].write_text('{"imei": "300234010123450"}')
    files["badhex.json"].write_text('{"data": "11zz"}')
    files["nan.json"].write_text('{"data": "11", "iridium_cep": NaN}')
    files["bad.geojson"].write_text('{"type": "Feature"}')
    files["deep.toml"].write_text("version = 1\n[[waypoint]]\ndepth_m = 60.0\nduration_s = 600\n")
    files["inexact.toml"].write_text(
        "version = 1\n[[waypoint]]\ndepth_m = 5.005\nduration_s = 600\n"
    )
    files["bad-config.toml"].write_text("[safety]\nmax_humidity_pct = 200.0\n")
    sbd_email(tmp_path, None, "noattachment.eml")
    files["noattachment.eml"] = tmp_path / "noattachment.eml"
    return files


HEX = encode_telemetry(FIX).hex()
LOOP = str(MISSIONS / "guerledan-loop.toml")
FLAT = str(MISSIONS / "guerledan.toml")


def mission(path: str, *extra: str, key: str = "{key}", counter: str = "1") -> list[str]:
    return ["encode-mission", path, "--key-file", key, "--counter", counter, *extra]


def command(*words: str) -> list[str]:
    return ["encode-command", *words, "--key-file", "{key}", "--counter", "1"]


HUMIDITY = "safety.max_humidity_pct"

BAD: list[tuple[list[str], str]] = [
    # decode
    (["decode", HEX[:-1]], "odd number of hex digits"),
    (["decode", HEX[:-2] + "zz"], "'z' is not a hex digit"),
    (["decode", HEX[:-2]], "43 bytes, layout 1 has 44 (truncated)"),
    (["decode", HEX + "00"], "trailing bytes"),
    (["decode", "11" + "00" * 340], "341 bytes, layout 1 has 44"),  # too long for a file name
    (["decode", "12" + HEX[2:]], "layout 2 is unknown"),
    (["decode", "{mt.sbd}"], "an MT command, not MO telemetry"),
    (["decode", "{short.sbd}"], "truncated"),
    (["decode", "{empty.sbd}"], "empty"),
    (["decode", "{big.sbd}"], "larger than 340 bytes"),
    (["decode", "missing.sbd"], "missing.sbd: no such file"),
    (["decode"], "give one of HEX"),
    (["decode", HEX, "--webhook", "{bad.json}"], "give one of HEX"),
    (["decode", "--webhook", "{bad.json}"], "not a JSON object"),
    (["decode", "--webhook", "{list.json}"], "not a JSON object"),
    (["decode", "--webhook", "{nodata.json}"], "no `data`"),
    (["decode", "--webhook", "{badhex.json}"], "not a hex digit"),
    (["decode", "--webhook", "{nan.json}"], "not a JSON object"),
    (["decode", "--email", "{noattachment.eml}"], "no .sbd attachment"),
    (["decode", "--email", "missing.eml"], "no such file"),
    (["decode", HEX, "--track", "{bad.geojson}"], "not a GeoJSON FeatureCollection"),
    # encode-mission
    (mission(FLAT), "would be 292 bytes"),
    (mission(LOOP, key="missing.key"), "missing.key: no such file"),
    (mission(LOOP, key="{short.key}"), "too short"),
    (mission(LOOP, key="{odd.key}"), "odd number"),
    (mission(LOOP, counter="0"), "0 is not in 1..4294967295"),
    (mission(LOOP, counter="4294967296"), "not in 1.."),
    (mission(LOOP, counter="seven"), "not an integer"),
    (["encode-mission", LOOP, "--key-file", "{key}"], "--counter"),
    (["encode-mission", LOOP, "--counter", "1"], "--key-file"),
    (mission("missing.toml"), "no such file"),
    (mission("{deep.toml}"), "beyond the configured limit"),
    (mission("{inexact.toml}"), "waypoint.0.depth_m = 5.005"),
    (mission(LOOP, "--config", "{bad-config.toml}"), "max_humidity_pct"),
    (mission(LOOP, "--out", "/nonexistent/x.sbd"), "cannot write"),
    # encode-command
    (command("set", "safety.max_depth_m=9"), "not a parameter"),
    (command("set", f"{HUMIDITY}=101"), "outside 10..100"),
    (command("set", HUMIDITY), "not KEY=VALUE"),
    (command("set", f"{HUMIDITY}=x"), "not a number"),
    (command("set", f"{HUMIDITY}=nan"), "outside"),
    (command("set", f"{HUMIDITY}=60", f"{HUMIDITY}=61"), "twice"),
    (command("sleep", "tomorrow"), "not an RFC 3339 UTC time"),
    (command("sleep", "now"), "not an RFC 3339"),
    (command("start", "1999-01-01T00:00:00Z"), "outside 2000"),
    (command("sleep", "2024-06-01T08:00:00.5Z"), "whole second"),
    (command("dance"), "invalid choice"),
    (["encode-command"], "required"),
    (["transmit"], "invalid choice"),
    ([], "required"),
]


@pytest.mark.parametrize(("argv", "message"), BAD, ids=[m for _, m in BAD])
def test_bad_input_is_one_line_and_exit_2(
    argv: list[str],
    message: str,
    bad_files: dict[str, Path],
    key_file: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    names = {**{k: str(v) for k, v in bad_files.items()}, "key": str(key_file)}
    argv = [names[a[1:-1]] if a.startswith("{") else a for a in argv]
    status, out, err = run(argv, capsys)
    assert status == 2
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("seabotd: error: "), err
    assert message in err
    assert "Traceback" not in err

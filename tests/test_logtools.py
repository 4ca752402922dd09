"""`seabotd log summary | plot | export | track` (`seabotd.logtools.log_main`)."""

from __future__ import annotations

import csv
import io
import json
import shutil
import sys
from pathlib import Path
from typing import Any

import pytest

from seabotd.config import Config
from seabotd.daemon import run_daemon
from seabotd.logtools import log_main
from seabotd.messages import DepthEstimate, DepthSetpoint, GnssFix, PistonState, SimTruth
from seabotd.mission.model import parse_mission
from seabotd.recorder import McapRecorder
from tests.conftest import RunVirtual
from tests.mcap_records import nth_chunk
from tests.test_recorder import utc_ns

FLOAT = "seabot-7"


def estimate(t: float, z: float) -> DepthEstimate:
    return DepthEstimate(t, z, 0.0, 1.5e-4, 2e-6, True, 1e-4, 1e-6, 1e-12, 1e-14, 0.0, 0)


def depth_at(t: float) -> float:
    """Down to 2 m past it (2.10 at 40 s), holding 2.05 m; up to 0.98 m for the 1 m stop;
    then surfacing, and a 5 m stop never reached."""
    if t < 40:
        return 2.1 * t / 40
    if t < 100:
        return 2.05
    if t < 160:
        return 0.98
    return 1.0


def stops() -> list[tuple[float, float, int, float, str]]:
    """(start, end, waypoint, target, phase)"""
    return [
        (0, 100, 0, 2.0, "dive"),
        (100, 160, 1, 1.0, "dive"),
        (160, 200, -1, 0.0, "surfacing"),
        (200, 260, 2, 5.0, "dive"),
    ]


def messages(truth: bool = True) -> list[Any]:
    out: list[Any] = []
    for k in range(0, 260 * 5):
        t = k / 5
        if k % 5 == 0:
            _, _, wp, target, phase = next(s for s in stops() if s[0] <= t < s[1])
            out.append(DepthSetpoint(t, target, 0.04, wp, phase))
            out.append(PistonState(t, 1200, -1.2e-4 + t * 1e-7, 1200, False, False, "reg", False))
        out.append(estimate(t, depth_at(t)))
        if truth:
            out.append(SimTruth(t, depth_at(t) + 0.01, 0.0, 3e-5, 0.0))
    for i in range(10):  # two surfacings, far apart
        out.append(GnssFix(i * 1.0, "", 48.0 + i * 1e-4, -3.0 - i * 1e-4, 1, 8, 1.0, 0.1, 90.0))
        out.append(GnssFix(200.0 + i, "", 48.01, -3.01 + i * 1e-4, 1, 8, 1.0, 0.1, 90.0))
    out.append(GnssFix(5.5, "", float("nan"), float("nan"), 0, 0, float("nan"), 0, 0))
    return sorted(out, key=lambda m: m.time_s)


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("logs") / "run-0001.mcap"
    with McapRecorder(path, FLOAT, utc_ns, backend="python") as rec:
        rec.write_many(messages())
    return path


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = log_main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def one_error(err: str, *parts: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("seabotd: error: "), err
    for part in parts:
        assert part in lines[0], err
    assert "Traceback" not in err


# -- summary ---------------------------------------------------------------------------


def test_summary_json_measures_each_stop(log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(["summary", str(log), "--json"], capsys)
    assert code == 0, err
    data = json.loads(out)
    rows = data["stops"]
    assert [r["waypoint"] for r in rows] == [0, 1, 2]  # surfacing (-1) is no stop
    assert [r["target_depth_m"] for r in rows] == [2.0, 1.0, 5.0]
    # The last one until the log ends (its last message, at 259.8 s).
    assert [r["duration_s"] for r in rows] == pytest.approx([100.0, 60.0, 59.8])
    assert [r["start_s"] for r in rows] == pytest.approx([0.0, 100.0, 200.0])
    assert [r["reached"] for r in rows] == [True, True, False]
    first, second, third = rows
    # Over the last half of each stop: 2.05 m for 2 m (past it on the way down), 0.98 m
    # for 1 m (past it on the way up), 1 m for 5 m (short of it: no overshoot).
    assert first["mean_abs_error_m"] == pytest.approx(0.05)
    assert first["max_overshoot_m"] == pytest.approx(0.05)
    assert second["mean_abs_error_m"] == pytest.approx(0.02)
    assert second["max_overshoot_m"] == pytest.approx(0.02)
    assert third["mean_abs_error_m"] == pytest.approx(4.0)
    assert third["max_overshoot_m"] == 0.0
    # The truth is 1 cm deeper than the estimate.
    assert first["true_mean_abs_error_m"] == pytest.approx(0.06)
    assert second["true_max_overshoot_m"] == pytest.approx(0.01)
    assert data["truth"] is True and data["unfinished"] == []
    assert data["duration_s"] == pytest.approx(259.8)


def test_summary_table(log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(["summary", str(log)], capsys)
    assert code == 0
    lines = out.splitlines()
    assert "mean_err_cm" in lines[1] and "true_err_cm" in lines[1]
    rows = [line.split() for line in lines[2:]]
    assert [r[:3] for r in rows] == [
        ["0", "dive", "2.00"],
        ["1", "dive", "1.00"],
        ["2", "dive", "5.00"],
    ]
    assert [r[5] for r in rows] == ["yes", "yes", "no"]
    assert rows[0][6:8] == ["5.00", "5.00"]


def test_summary_without_truth_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "float.mcap"
    with McapRecorder(path, FLOAT, utc_ns, backend="python") as rec:
        rec.write_many(messages(truth=False))
    code, out, _ = run(["summary", str(path), "--json"], capsys)
    assert code == 0
    data = json.loads(out)
    assert data["truth"] is False
    assert all(r["true_mean_abs_error_m"] is None for r in data["stops"])  # strict JSON
    code, out, _ = run(["summary", str(path)], capsys)
    assert "no sim/truth" in out.splitlines()[0]


def crashed_copy(log_dir: Path, cut_last_chunk: bool) -> tuple[Path, int]:
    """A log as kill -9 (or a power cut mid-write) leaves it: flushed every 20 s, never
    finished; returns it and how many of its depth estimates were flushed whole."""
    path = log_dir / "crash-0001.mcap"
    rec = McapRecorder(path, FLOAT, utc_ns, backend="python")
    msgs = [m for m in messages() if m.time_s < 150]
    flushed = 0
    sizes = []
    for k in range(0, 150, 20):
        batch = [m for m in msgs if k <= m.time_s < k + 20]
        rec.write_many(batch)
        rec.flush()
        flushed = sum(isinstance(m, DepthEstimate) for m in msgs if m.time_s < k + 20)
        sizes.append(rec.statistics().file_bytes)
    copy = log_dir / "copy.bin"
    shutil.copy(path, copy)
    rec.close()
    shutil.move(copy, path)
    if cut_last_chunk:
        with open(path, "r+b") as f:
            f.truncate(sizes[-2] + 40)  # inside the last chunk: its 10 s are lost
        flushed -= 10 * 5
    return path, flushed


@pytest.mark.parametrize("cut", [False, True], ids=["killed", "torn"])
def test_every_tool_reads_a_file_left_by_a_crash(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], cut: bool
) -> None:
    path, flushed = crashed_copy(tmp_path, cut)
    code, out, err = run(["summary", str(path), "--json"], capsys)
    assert code == 0, err
    assert "unfinished" in err and err.startswith("seabotd: note: ")
    data = json.loads(out)
    assert data["unfinished"] == [str(path)]
    assert [r["waypoint"] for r in data["stops"]] == [0, 1]
    code, out, err = run(["export", str(path), "--topic", "depth_estimate"], capsys)
    assert code == 0, err
    assert len(out.splitlines()) == 1 + flushed
    code, out, _ = run(["track", str(path)], capsys)
    assert code == 0 and json.loads(out)["type"] == "FeatureCollection"


def test_the_files_of_a_run_are_read_together(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first = tmp_path / "run-0001.mcap"
    rec = McapRecorder(first, FLOAT, utc_ns, backend="python")
    msgs = messages()
    rec.write_many(m for m in msgs if m.time_s < 130)
    second = rec.rotate()
    rec.write_many(m for m in msgs if m.time_s >= 130)
    rec.close()
    code, out, err = run(["summary", str(second), str(first), "--json"], capsys)
    assert code == 0, err
    rows = json.loads(out)["stops"]
    assert [r["waypoint"] for r in rows] == [0, 1, 2]
    assert rows[1]["duration_s"] == pytest.approx(60.0)  # across the two files
    assert "runs" not in err  # one run: nothing to say


def test_files_of_two_runs_are_read_together_and_said_to_be(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`summary A.mcap B.mcap` of two runs merged them without a word."""
    other = tmp_path / "seabot-7-20261218T120000Z-0001.mcap"
    shutil.copy(log, other)
    code, _, err = run(["summary", str(log), str(other)], capsys)
    assert code == 0, err
    assert "seabotd: note: the files are of 2 runs (run, seabot-7-20261218T120000Z)" in err


# -- export ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "topic", ["depth_estimate", "depth/estimate", f"seabot/{FLOAT}/depth_estimate"]
)
def test_export_writes_one_csv_row_per_message(
    log: Path, capsys: pytest.CaptureFixture[str], topic: str
) -> None:
    code, out, err = run(["export", str(log), "--topic", topic], capsys)
    assert code == 0, err
    rows = list(csv.reader(io.StringIO(out)))
    assert rows[0] == [
        "log_time",
        "time_s",
        "depth_m",
        "velocity_m_s",
        "v0_m3",
        "chi_m2",
        "valid",
        "depth_var_m2",
        "velocity_var_m2_s2",
        "v0_var_m6",
        "chi_var_m4",
        "innovation_m",
        "rejected",
        "grounded",
        "contradicted_m",
    ]
    assert len(rows) == 1 + 260 * 5
    assert rows[1][0] == str(utc_ns(0.0)) and rows[1][6] == "true"
    assert float(rows[201][2]) == pytest.approx(depth_at(40.0))
    times = [int(r[0]) for r in rows[1:]]
    assert times == sorted(times)


def test_export_flattens_the_foxglove_channels(
    log: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = run(["export", str(log), "--topic", "gnss/location"], capsys)
    assert code == 0
    rows = list(csv.reader(io.StringIO(out)))
    assert rows[0][:4] == ["log_time", "timestamp.sec", "timestamp.nsec", "frame_id"]
    assert len(rows) == 1 + 20  # the fix without a position is not a location
    cov = rows[0].index("position_covariance")
    assert json.loads(rows[1][cov])[0] == pytest.approx(9.0)


def test_an_unknown_topic_lists_the_topics(log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(["export", str(log), "--topic", "depth_truth"], capsys)
    assert code == 2 and out == ""
    one_error(
        err, "no topic 'depth_truth'", f"seabot/{FLOAT}/depth_estimate", f"seabot/{FLOAT}/sim/truth"
    )


# -- track -----------------------------------------------------------------------------


def test_track_is_geojson_of_lon_lat(log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(["track", str(log)], capsys)
    assert code == 0, err
    geo = json.loads(out)
    assert geo["type"] == "FeatureCollection"
    (line,) = [f for f in geo["features"] if f["geometry"]["type"] == "LineString"]
    coords = line["geometry"]["coordinates"]
    assert len(coords) == 20  # every fix with a position, in time order
    assert coords[0] == [-3.0, 48.0]  # [lon, lat]
    assert coords[1] == pytest.approx([-3.0001, 48.0001])
    assert line["properties"]["float_id"] == FLOAT
    points = [f for f in geo["features"] if f["geometry"]["type"] == "Point"]
    assert [p["properties"].get("surfacing") for p in points] == [1, 2, None]
    assert points[1]["geometry"]["coordinates"] == [-3.01, 48.01]
    assert points[-1]["properties"]["last"] is True


def test_track_without_a_fix_is_an_empty_collection(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "deep.mcap"
    with McapRecorder(path, FLOAT, utc_ns, backend="python") as rec:
        rec.write(estimate(1.0, 3.0))
    code, out, err = run(["track", str(path)], capsys)
    assert code == 0
    assert json.loads(out) == {"type": "FeatureCollection", "features": []}
    assert "no GNSS fix" in err


# -- plot ------------------------------------------------------------------------------


def test_plot_writes_an_image(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    out_png = tmp_path / "run.png"
    code, out, err = run(["plot", str(log), "-o", str(out_png)], capsys)
    assert code == 0, err
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out_png.stat().st_size > 20_000  # two axes of curves, not an empty canvas
    assert f"plot: {out_png}" in out


def test_plot_without_matplotlib_says_how_to_get_it(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    code, _, err = run(["plot", str(log), "-o", str(tmp_path / "x.png")], capsys)
    assert code == 2
    one_error(err, "matplotlib", "pip install 'seabotd[plot]'")
    assert not (tmp_path / "x.png").exists()


def test_plot_into_a_missing_directory_is_one_line(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    code, _, err = run(["plot", str(log), "-o", str(tmp_path / "no" / "x.png")], capsys)
    assert code == 2
    one_error(err, "cannot write")


def test_plot_never_overwrites_a_log_nor_writes_beside_a_directory(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`log plot victim.png` (an MCAP so named) replaced the log by its own plot; `-o`
    an existing directory wrote `<directory>.png` beside it."""
    victim = tmp_path / "victim.png"
    victim.write_bytes(log.read_bytes())
    code, _, err = run(["plot", str(victim)], capsys)
    assert code == 2
    one_error(err, f"cannot write {victim}", "one of the logs read")
    assert victim.read_bytes() == log.read_bytes()
    (tmp_path / "figs").mkdir()
    code, _, err = run(["plot", str(log), "-o", str(tmp_path / "figs")], capsys)
    assert code == 2
    one_error(err, "is a directory")
    assert not (tmp_path / "figs.png").exists()


# -- bad input -------------------------------------------------------------------------


@pytest.mark.parametrize("tool", ["summary", "plot", "export", "track"])
def test_bad_files_are_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], tool: str
) -> None:
    extra = ["--topic", "x"] if tool == "export" else []
    missing = tmp_path / "nope.mcap"
    code, _, err = run([tool, str(missing), *extra], capsys)
    assert code == 2
    one_error(err, str(missing), "no such file")
    text = tmp_path / "notes.mcap"
    text.write_text("a mission report, not a log\n")
    code, _, err = run([tool, str(text), *extra], capsys)
    assert code == 2
    one_error(err, str(text), "not an MCAP file")
    cut = tmp_path / "cut.mcap"  # a run that died writing its first bytes
    cut.write_bytes(b"\x89MCAP")
    code, _, err = run([tool, str(cut), *extra], capsys)
    assert code == 2
    one_error(err, str(cut), "cut short in its header (5 of the 8 bytes of MCAP magic)")
    code, _, err = run([tool, str(tmp_path), *extra], capsys)
    assert code == 2
    one_error(err, "directory")


def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert log_main([]) == 2
    assert log_main(["export", "x.mcap"]) == 2  # --topic is required
    assert log_main(["frobnicate", "x.mcap"]) == 2
    assert log_main(["--help"]) == 0
    capsys.readouterr()


# -- a real run ------------------------------------------------------------------------


def test_the_tools_on_a_simulated_run(
    tmp_path: Path, run_virtual: RunVirtual, capsys: pytest.CaptureFixture[str]
) -> None:
    mission = parse_mission(
        {"version": 1, "start": "now", "waypoint": [{"depth_m": 1.0, "duration_s": 400}]}
    )
    path = tmp_path / "seabot1-20191010T150000Z-0001.mcap"
    run_virtual(run_daemon(Config(), mission, log_path=path))
    code, out, err = run(["summary", str(path), "--json"], capsys)
    assert code == 0, err
    (stop,) = json.loads(out)["stops"]
    assert stop["reached"] is True and stop["target_depth_m"] == 1.0
    assert stop["duration_s"] == pytest.approx(400.0, abs=2.0)
    assert stop["true_mean_abs_error_m"] < 0.05  # the float holds its depth
    assert abs(stop["mean_abs_error_m"] - stop["true_mean_abs_error_m"]) < 0.01
    if "matplotlib" in sys.modules or _has_matplotlib():
        code, _, err = run(["plot", str(path), "-o", str(tmp_path / "p.png")], capsys)
        assert code == 0, err


def _has_matplotlib() -> bool:
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None


def _chunked(path: Path, msgs: list[Any], chunk: int) -> tuple[bytearray, int, int]:
    """`msgs` written to `path` one chunk per 50 s; the file's bytes, and the offset
    and record length of its `chunk`-th chunk (1 is the first)."""
    with McapRecorder(path, FLOAT, utc_ns, backend="python") as rec:
        for k in range(0, 260, 50):
            rec.write_many([m for m in msgs if k <= m.time_s < k + 50])
            rec.flush()
    data = bytearray(path.read_bytes())
    pos, length = nth_chunk(data, chunk)
    return data, pos, length


def _damaged(log_dir: Path, how: str) -> tuple[Path, int]:
    """A finished log whose second chunk is damaged (`how`: its compressed records
    flipped, or an absurd uncompressed size); returns it and the depth estimates of its
    first chunk."""
    import struct

    path = log_dir / f"damaged-{how}-0001.mcap"
    msgs = messages()
    data, pos, _ = _chunked(path, msgs, 2)
    body = pos + 9
    if how == "size":
        data[body + 16 : body + 24] = struct.pack("<Q", 2**40)
    else:
        compression_length = struct.unpack_from("<I", data, body + 28)[0]
        records = body + 32 + compression_length + 8
        for i in range(200, 260):
            data[records + i] ^= 0xFF
    path.write_bytes(bytes(data))
    return path, sum(isinstance(m, DepthEstimate) for m in msgs if m.time_s < 50)


@pytest.mark.parametrize("how", ["bytes", "size"])
def test_a_damaged_chunk_in_a_finished_file_is_read_up_to_it_without_a_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], how: str
) -> None:
    """A bad CRC was read silently; a lying length gave a MemoryError traceback."""
    path, first_chunk = _damaged(tmp_path, how)
    code, out, err = run(["export", str(path), "--topic", "depth_estimate"], capsys)
    assert code == 0 and "Traceback" not in err, err
    total = sum(isinstance(m, DepthEstimate) for m in messages())
    if how == "bytes":  # the CRC says so; a lying size may still decompress right
        assert "unreadable through its index (CRCValidationError" in err, err
        assert "is damaged (" in err and "1 damaged, skipped" in err, err
        # Only the damaged chunk (50 s of estimates, at 5 Hz) is lost: the rest of the
        # file is read past it (the scan stopped there, and lost the rest).
        assert len(out.splitlines()) == 1 + total - 250
    else:
        assert len(out.splitlines()) >= 1 + first_chunk
    for tool in (["summary", str(path)], ["track", str(path)]):
        code, _, err = run(tool, capsys)
        assert code == 0 and "Traceback" not in err, err


def test_a_plot_named_without_a_suffix_says_the_file_it_wrote(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`-o out` wrote out.png and said "plot: out"."""
    code, out, err = run(["plot", str(log), "-o", str(tmp_path / "out")], capsys)
    assert code == 0, err
    assert f"plot: {tmp_path / 'out.png'}" in out and (tmp_path / "out.png").exists()


@pytest.mark.parametrize("tool", ["export", "track", "summary"])
def test_output_that_cannot_be_written_is_one_line(tool: str, log: Path) -> None:
    """> /dev/full gave a traceback (ENOSPC); a closed stdout a TypeError."""
    import subprocess
    import sys

    argv = [sys.executable, "-m", "seabotd.cli", "log", tool, str(log)]
    if tool == "export":
        argv += ["--topic", "depth_estimate"]
    with open("/dev/full", "w") as full:
        done = subprocess.run(argv, stdout=full, stderr=subprocess.PIPE, text=True, timeout=60)
    assert done.returncode == 1, done.stderr
    assert done.stderr.strip().splitlines() == [
        "seabotd: error: cannot write the output: No space left on device"
    ]
    closed = subprocess.run(
        argv,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        timeout=60,
        preexec_fn=lambda: __import__("os").close(1),
    )
    assert closed.returncode == 2, closed.stderr
    assert "standard output is closed" in closed.stderr and "Traceback" not in closed.stderr


def test_a_file_named_twice_is_read_once(log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`log export run-0001.mcap run-*.mcap` doubled every row."""
    code, out, err = run(["export", str(log), str(log), "--topic", "depth_estimate"], capsys)
    assert code == 0, err
    assert len(out.splitlines()) == 1 + 260 * 5


def test_track_leaves_out_positions_off_the_globe(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "odd.mcap"
    with McapRecorder(path, FLOAT, utc_ns, backend="python") as rec:
        rec.write(GnssFix(1.0, "", 95.0, 200.0, 1, 8, 1.0, 0.1, 90.0))
        rec.write(GnssFix(2.0, "", 48.0, -3.0, 1, 8, 1.0, 0.1, 90.0))
    code, out, err = run(["track", str(path)], capsys)
    assert code == 0, err
    points = [f["geometry"]["coordinates"] for f in json.loads(out)["features"]]
    assert all(c == [-3.0, 48.0] for c in points), points


@pytest.mark.parametrize("chunk", [1, 2, 6])
def test_one_flipped_bit_loses_its_chunk_not_the_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], chunk: int
) -> None:
    """A bit flipped in the first chunk of a finished 14-chunk log: every tool read 0
    messages ("unfinished ... read 0 messages up to there") and exited 0. Each chunk
    lost now costs its own messages only, whichever it is, and is named damaged."""
    path = tmp_path / "flip-0001.mcap"
    msgs = messages()
    data, pos, length = _chunked(path, msgs, chunk)
    data[pos + 9 + length - 7] ^= 0x10  # a bit of its compressed records
    path.write_bytes(bytes(data))
    lost = sum(
        isinstance(m, DepthEstimate) for m in msgs if (chunk - 1) * 50 <= m.time_s < chunk * 50
    )
    total = sum(isinstance(m, DepthEstimate) for m in msgs)
    code, out, err = run(["export", str(path), "--topic", "depth_estimate"], capsys)
    assert code == 0 and "Traceback" not in err, err
    assert len(out.splitlines()) == 1 + total - lost, err
    assert f"{path} is damaged (" in err and "unfinished" not in err, err
    times = [float(row.split(",")[0]) for row in out.splitlines()[1:]]
    assert times == sorted(times)


def test_a_flipped_bit_in_the_summary_renames_no_channel(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """One byte of a channel's topic flipped in the summary: `export --topic
    depth_estimate` said there was none ('depth^estimate'), and `summary` printed an
    empty table without a note. The footer's CRC says the summary is damaged: the file
    is read by its data section, whole."""
    import struct

    data = bytearray(log.read_bytes())
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
    at = data.index(b"depth_estimate", summary_start)
    data[at + 5] ^= 0x01
    path = tmp_path / "summary-0001.mcap"
    path.write_bytes(bytes(data))
    total = sum(isinstance(m, DepthEstimate) for m in messages())
    code, out, err = run(["export", str(path), "--topic", "depth_estimate"], capsys)
    assert code == 0, err
    assert len(out.splitlines()) == 1 + total
    assert "its summary does not check out (CRC)" in err


@pytest.mark.parametrize("cut", [1, 5, 8])
def test_a_log_cut_in_its_closing_magic_says_so(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], cut: int
) -> None:
    """Cut 1 to 8 bytes short: 'is damaged (); read ... messages', no reason given."""
    path = tmp_path / "cut-0001.mcap"
    path.write_bytes(log.read_bytes()[:-cut])
    code, _, err = run(["summary", str(path)], capsys)
    assert code == 0, err
    assert "cut short in its closing magic" in err and "()" not in err, err

"""`seabotd mission import`: SeaBot XML missions (both dialects) to the TOML format
(docs/mission.md, "Importing SeaBot XML missions")."""

from __future__ import annotations

import io
import math
import os
import re
import time
import tomllib
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from seabotd.mission.import_cli import mission_import_main
from seabotd.mission.model import Mission, load_mission, parse_mission
from seabotd.mission.xml_import import (
    Conversion,
    XmlImportError,
    convert,
    format_conversion,
    lambert93_to_wgs84,
    parse_utc_offset,
)

DATA = Path(__file__).resolve().parents[1] / "data" / "seabot_xml"
SEABOT1 = DATA / "seabot1_yoyo.xml"
SEABOT2 = DATA / "seabot2_thermocline.xml"


def run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = mission_import_main(argv, stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def line_of(path: Path, needle: str, nth: int = 1) -> int:
    """The line (from 1) of the `nth` occurrence of `needle` in `path`: the tests find the
    lines in the fixture itself, not from the converter."""
    seen = 0
    for number, text in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if needle in text:
            seen += 1
            if seen == nth:
                return number
    raise AssertionError(f"{needle!r} not {nth} times in {path}")


def schedule(mission: Mission) -> list[tuple[float, float, bool]]:
    return [(w.depth_m, w.duration_s, w.seafloor) for w in mission.waypoint]


def mission_xml(paths: str, offset: str = "", extra: str = "") -> str:
    return (
        '<?xml version="1.0"?>\n<mission>\n'
        f"<offset>{offset}</offset>\n{extra}<paths>\n{paths}\n</paths>\n</mission>\n"
    )


def waypoint(inner: str, tag: str = "waypoint") -> str:
    return f"<{tag}>{inner}</{tag}>"


def error_of(tmp_path: Path, text: str, name: str = "m.xml") -> tuple[Path, str]:
    """Run the CLI on `text`: it must fail with exit 2 and one error line, no output."""
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    code, out, err = run([str(path)])
    assert code == 2, err
    assert out == ""
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert "Traceback" not in err
    assert err.startswith(f"seabotd: error: {path}"), err
    return path, err.strip()


# -- Lambert-93, computed independently ----------------------------------------------------

# GRS80 and the defining parameters of Lambert-93 (EPSG:2154): standard parallels 44 and
# 49 N, latitude of origin 46.5 N, central meridian 3 E, false easting 700 000 m, false
# northing 6 600 000 m. The inverse is Snyder's Lambert conformal conic, 2 standard
# parallels (USGS Professional Paper 1395, eqs 15-9 to 15-11, 7-9, 14-15), written here
# without pyproj.
_A = 6378137.0
_F = 1 / 298.257222101
_E = math.sqrt(_F * (2 - _F))


def _m(phi: float) -> float:
    return math.cos(phi) / math.sqrt(1 - (_E * math.sin(phi)) ** 2)


def _t(phi: float) -> float:
    s = _E * math.sin(phi)
    return math.tan(math.pi / 4 - phi / 2) / math.pow((1 - s) / (1 + s), _E / 2)


_P1, _P2, _P0, _L0 = (math.radians(d) for d in (44.0, 49.0, 46.5, 3.0))
_N = (math.log(_m(_P1)) - math.log(_m(_P2))) / (math.log(_t(_P1)) - math.log(_t(_P2)))
_AF = _A * _m(_P1) / (_N * _t(_P1) ** _N)
_R0 = _AF * _t(_P0) ** _N


def snyder_lambert93(east: float, north: float) -> tuple[float, float]:
    """(lat, lon) in degrees of a Lambert-93 position, by hand."""
    dx, dy = east - 700_000.0, _R0 - (north - 6_600_000.0)
    t = (math.hypot(dx, dy) / _AF) ** (1 / _N)
    phi = math.pi / 2 - 2 * math.atan(t)
    for _ in range(30):
        s = _E * math.sin(phi)
        phi = math.pi / 2 - 2 * math.atan(t * math.pow((1 - s) / (1 + s), _E / 2))
    return math.degrees(phi), math.degrees(math.atan2(dx, dy) / _N + _L0)


def test_the_independent_projection_has_ign_published_constants() -> None:
    # IGN publishes Lambert-93's n = 0.7256077650, C = 11 754 255.426 m and
    # Ys = 12 655 612.050 m (notice NTG_71): the hand-written inverse uses the same cone.
    assert abs(_N - 0.7256077650) < 1e-10
    assert abs(_AF - 11_754_255.426) < 1e-3
    assert abs(6_600_000.0 + _R0 - 12_655_612.050) < 1e-3


def test_lambert93_origin_is_3e_46_5n() -> None:
    # By definition of EPSG:2154, (700 000, 6 600 000) is 3 E, 46.5 N.
    lat, lon = lambert93_to_wgs84(700_000.0, 6_600_000.0)
    assert lat == pytest.approx(46.5, abs=1e-9)
    assert lon == pytest.approx(3.0, abs=1e-9)


@pytest.mark.parametrize(
    ("east", "north", "lat", "lon"),
    [
        # Guerledan lake (a first-SeaBot station): 48.198102 N, 3.016496 W; Brest harbour:
        # 48.389213 N, 4.467382 W; a point near Marseille, far from the origin. The values
        # are the hand-written inverse's (snyder_lambert93), rounded to 1e-6 degree.
        (253_402.0, 6_805_661.0, 48.198102, -3.016496),
        (148_000.0, 6_836_000.0, 48.389213, -4.467382),
        (1_000_000.0, 6_200_000.0, 42.836775, 6.666842),
    ],
)
def test_lambert93_against_reference_points(
    east: float, north: float, lat: float, lon: float
) -> None:
    assert snyder_lambert93(east, north) == pytest.approx((lat, lon), abs=1e-6)
    got = lambert93_to_wgs84(east, north)
    assert got == pytest.approx(snyder_lambert93(east, north), abs=1e-8)  # about 1 mm
    assert got == pytest.approx((lat, lon), abs=1e-6)


# -- the seabot1 dialect (the first SeaBot, ROS 1) -----------------------------------------


def test_seabot1_example_converts_to_the_expected_toml(tmp_path: Path) -> None:
    out_path = tmp_path / "yoyo.toml"
    code, out, err = run([str(SEABOT1), "-o", str(out_path)])
    assert code == 0, err
    assert out == ""
    got = load_mission(out_path)
    expected = load_mission(DATA / "seabot1_yoyo.toml")
    assert got == expected
    assert got.version == 2
    assert got.start == datetime(2021, 6, 14, 9, 30, tzinfo=UTC)


def test_seabot1_loop_expands_to_the_expected_schedule() -> None:
    mission = convert(SEABOT1.read_text(encoding="utf-8"), str(SEABOT1)).mission
    # 240 s at the surface; 3 x (600 s at 4 m, 300 s at 1 m), 2.5 m deeper each time;
    # 900 s on the bottom at 12 m; the surface until 7200 s after the start.
    assert schedule(mission) == [
        (0.0, 240.0, False),
        (4.0, 600.0, False),
        (1.0, 300.0, False),
        (6.5, 600.0, False),
        (3.5, 300.0, False),
        (9.0, 600.0, False),
        (6.0, 300.0, False),
        (12.0, 900.0, True),
        (0.0, 7200.0 - 3840.0, False),
    ]
    assert mission.duration_s == 7200.0
    assert [w.limit_velocity_m_s for w in mission.waypoint][1:3] == [0.03, None]
    assert mission.waypoint[1].approach_velocity_m_s == 0.5


def test_seabot1_warnings_name_each_element_and_line() -> None:
    conversion = convert(SEABOT1.read_text(encoding="utf-8"), str(SEABOT1))
    got = {(w.line, w.message.split(":")[0]) for w in conversion.warnings}
    assert (line_of(SEABOT1, "<mission id"), 'attribute id="3" of <mission> is not read by') in {
        (w.line, w.message[: len('attribute id="3" of <mission> is not read by')])
        for w in conversion.warnings
    }
    assert (line_of(SEABOT1, "<depth>6.0"), "step.1.step.0") in got
    # The GNSS targets of the surface waypoints became `goto`s, and <enable_thrusters>
    # false is what a waypoint without one does: nothing lost, nothing warned.
    assert len(conversion.warnings) == 3  # and the <paths type="0"> attribute
    for w in conversion.warnings:
        assert str(w) == f"{SEABOT1}:{w.line}: {w.message}"


def test_seabot1_gnss_targets_of_surface_waypoints_become_gotos_in_wgs84() -> None:
    conversion = convert(SEABOT1.read_text(encoding="utf-8"), str(SEABOT1))
    assert not [w for w in conversion.warnings if "GNSS target" in w.message]
    gotos = [w.goto for w in conversion.mission.waypoint if w.goto is not None]
    assert len(gotos) == 2
    for goto, (east, north) in zip(gotos, [(253250, 6805702), (253310, 6805655)], strict=True):
        lat, lon = snyder_lambert93(east, north)
        assert abs(goto.lat_deg - lat) < 2e-7 and abs(goto.lon_deg - lon) < 2e-7
        assert 48.19 < lat < 48.21 and -3.03 < lon < -3.00  # on Guerledan lake


def test_a_target_on_a_deep_waypoint_or_with_the_thrusters_off_is_warned() -> None:
    xml = SEABOT1.read_text(encoding="utf-8").replace(
        "<depth>0</depth>", "<depth>0</depth>\n<enable_thrusters>false</enable_thrusters>", 1
    )
    conversion = convert(xml, str(SEABOT1))
    targets = [w for w in conversion.warnings if "GNSS target" in w.message]
    assert len(targets) == 1 and "cannot be expressed yet" in targets[0].message
    assert conversion.mission.waypoint[0].goto is None


def test_seabot1_cli_prints_one_warning_line_per_element() -> None:
    code, out, err = run([str(SEABOT1)])
    assert code == 0
    lines = err.splitlines()
    assert len(lines) == 3
    assert all(re.match(rf"seabotd: warning: {re.escape(str(SEABOT1))}:\d+: ", x) for x in lines)
    assert f"{SEABOT1}:{line_of(SEABOT1, '<depth>6.0')}: step.1.step.0: <depth> given twice" in err
    # the TOML keeps them too, as comments
    assert out.count("# warning: line ") == 3
    assert "[[step.step]]" in out


# -- the seabot2 dialect (SeaBot 2, ROS 2) -------------------------------------------------


def test_seabot2_example_converts_to_the_expected_toml(tmp_path: Path) -> None:
    code, out, err = run([str(SEABOT2)])
    assert code == 0, err
    path = tmp_path / "thermocline.toml"
    path.write_text(out, encoding="utf-8")
    got = load_mission(path)
    assert got == load_mission(DATA / "seabot2_thermocline.toml")
    assert out.startswith("# Converted by `seabotd mission import` from ")
    assert "# description: Thermocline survey (importer test)\n" in out
    assert "seabot2" in out.splitlines()[1]


def test_seabot2_nested_loops_expand_to_the_expected_schedule() -> None:
    mission = convert(SEABOT2.read_text(encoding="utf-8"), str(SEABOT2)).mission
    yoyo = [(9.0, 120.0, False), (7.0, 120.0, False)] * 3
    deeper = [(9.0 + 1.5, 120.0, False), (7.0 + 1.5, 120.0, False)] * 3
    assert schedule(mission) == [
        (0.0, 300.0, False),
        (6.0, 900.0, False),
        *yoyo,
        (7.5, 900.0, False),
        *deeper,
        (3.0, 1200.0, False),  # the <temperature_profile>, a yoyo
        (0.0, 9000.0 - 3540.0 - 1200.0, False),
    ]


def test_seabot2_unmappable_steps_named_with_their_lines() -> None:
    conversion = convert(SEABOT2.read_text(encoding="utf-8"), str(SEABOT2))
    assert conversion.dialect == "seabot2"
    by_line = {w.line: w.message for w in conversion.warnings}
    assert set(by_line) == {
        line_of(SEABOT2, "<temperature_keeping>"),
        line_of(SEABOT2, "<max_delay>"),
        line_of(SEABOT2, "<seafloor_landing>"),
        line_of(SEABOT2, "<gnss_profile>"),
    }
    keeping = by_line[line_of(SEABOT2, "<temperature_keeping>")]
    assert keeping.startswith('<temperature_keeping> step (temperature "12.5"')
    assert "gives no depth window" in keeping
    assert "begin 1800 s earlier" in keeping
    delay = by_line[line_of(SEABOT2, "<max_delay>")]
    assert delay.startswith("step.2: <max_delay> 200 s ")
    assert "not converted" in delay
    gnss = by_line[line_of(SEABOT2, "<gnss_profile>")]
    lat, lon = snyder_lambert93(253180, 6805630)
    assert f"east=253180, north=6805630 (lat {lat:.6f}, lon {lon:.6f})" in gnss


def test_a_seabot2_file_without_loops_is_version_1(tmp_path: Path) -> None:
    text = mission_xml(
        waypoint(
            "<duration>12000</duration><depth>13.0</depth><limit_velocity>0.1</limit_velocity>",
            "waypoint_depth",
        ),
        extra="<description>Static</description>\n",
    )
    conversion = convert(text, "s.xml")
    assert conversion.dialect == "seabot2"
    assert conversion.warnings == ()
    assert conversion.mission.version == 1
    path = tmp_path / "s.toml"
    path.write_text(format_conversion(conversion), encoding="utf-8")
    assert "[[waypoint]]" in path.read_text(encoding="utf-8")
    loaded = load_mission(path)
    assert schedule(loaded) == [(13.0, 12000.0, False)]
    assert loaded.waypoint[0].limit_velocity_m_s == 0.1
    assert loaded.start == "now"


def test_a_seabot1_only_element_in_seabot2_is_named_not_converted() -> None:
    text = mission_xml(
        waypoint(
            "<duration>60</duration>\n<depth>2</depth>\n<approach_velocity>0.5</approach_velocity>",
            "waypoint_depth",
        )
    )
    conversion = convert(text, "s.xml")
    assert conversion.mission.waypoint[0].approach_velocity_m_s is None
    (w,) = conversion.warnings
    assert w.line == 7
    assert "<approach_velocity> in <waypoint_depth> is not read by" in w.message


def test_forcing_a_dialect(tmp_path: Path) -> None:
    path = tmp_path / "s.xml"
    path.write_text(
        mission_xml(
            waypoint("<duration>60</duration><depth>2</depth>")
            + "\n"
            + waypoint("<duration>60</duration><depth>3</depth>", "waypoint_depth")
        ),
        encoding="utf-8",
    )
    code, out, err = run([str(path), "--dialect", "seabot1"])
    assert code == 0
    assert f"{path}:6: <waypoint_depth> in <paths> is not read by" in err
    assert out.count("[[waypoint]]") == 1
    code, out, err = run([str(path)])  # detected: seabot2, which reads both
    assert code == 0 and err == ""
    assert out.count("[[waypoint]]") == 2


# -- values: booleans, start time, east and north ------------------------------------------


@pytest.mark.parametrize("text", ["False", "false", "FALSE", " 0 ", "0"])
def test_false_booleans_read_as_false(text: str) -> None:
    xml = mission_xml(
        waypoint(
            f"<duration>60</duration><depth>3</depth><seafloor_landing>{text}</seafloor_landing>"
        )
    )
    mission = convert(xml, "b.xml").mission
    assert mission.waypoint[0].seafloor is False
    assert mission.version == 1  # nothing of version 2 left


@pytest.mark.parametrize("text", ["True", "true", "TRUE", "1"])
def test_true_booleans_read_as_true(text: str) -> None:
    xml = mission_xml(
        waypoint(
            f"<duration>60</duration><depth>3</depth><seafloor_landing>{text}</seafloor_landing>"
        )
    )
    assert convert(xml, "b.xml").mission.waypoint[0].seafloor is True


@pytest.mark.parametrize("text", ["yes", "", "2", "Falsch", "-1", "false false"])
def test_other_booleans_are_refused_with_their_line(tmp_path: Path, text: str) -> None:
    xml = mission_xml(
        waypoint(
            f"<duration>60</duration>\n<depth>3</depth>\n<enable_thrusters>{text}"
            "</enable_thrusters>"
        )
    )
    path, err = error_of(tmp_path, xml)
    assert err.startswith(f"seabotd: error: {path}:7: <enable_thrusters> ")
    assert "is not a boolean" in err


START = (
    "<start_time_utc><year>2019</year><month>10</month><day>10</day><hour>08</hour>"
    "<min>00</min></start_time_utc>"
)


@pytest.fixture
def paris() -> Iterator[None]:
    """The process in Paris summer time (UTC+2 in October 2019) while a test runs."""
    before = os.environ.get("TZ")
    os.environ["TZ"] = "Europe/Paris"
    time.tzset()
    try:
        yield
    finally:
        if before is None:
            del os.environ["TZ"]
        else:
            os.environ["TZ"] = before
        time.tzset()


def test_start_time_is_read_as_utc_whatever_the_local_zone(paris: None) -> None:
    assert time.localtime(1570694400).tm_hour == 10  # 08:00 UTC is 10:00 in Paris
    xml = mission_xml(waypoint("<duration>60</duration><depth>3</depth>"), offset=START)
    mission = convert(xml, "t.xml").mission
    assert mission.start == datetime(2019, 10, 10, 8, 0, tzinfo=UTC)
    assert format_conversion(convert(xml, "t.xml")).count('start = "2019-10-10T08:00:00Z"') == 1


def test_start_time_with_an_explicit_utc_offset(tmp_path: Path) -> None:
    path = tmp_path / "t.xml"
    path.write_text(
        mission_xml(waypoint("<duration>60</duration><depth>3</depth>"), offset=START),
        encoding="utf-8",
    )
    code, out, err = run([str(path), "--utc-offset", "+02:00"])
    assert code == 0, err
    assert 'start = "2019-10-10T06:00:00Z"' in out
    assert "# start_time_utc read at UTC+02:00, here in UTC." in out
    code, out, _ = run([str(path), "--utc-offset", "-0130"])
    assert 'start = "2019-10-10T09:30:00Z"' in out
    code, _, err = run([str(path), "--utc-offset", "2h"])
    assert code == 2 and err.startswith("seabotd: error: --utc-offset: ")


def test_parse_utc_offset() -> None:
    assert parse_utc_offset("Z") == timedelta(0)
    assert parse_utc_offset("+05:45") == timedelta(hours=5, minutes=45)
    assert parse_utc_offset("-10:00") == -timedelta(hours=10)
    for bad in ("+15:00", "+02:60", "02:00", ""):
        with pytest.raises(ValueError):
            parse_utc_offset(bad)


def test_without_start_time_the_start_is_now() -> None:
    xml = mission_xml(waypoint("<duration>60</duration><depth>3</depth>"))
    assert convert(xml, "t.xml").mission.start == "now"


def test_an_incomplete_or_impossible_start_time_is_refused(tmp_path: Path) -> None:
    partial = START.replace("<min>00</min>", "")
    _, err = error_of(tmp_path, mission_xml(waypoint("<duration>6</duration>"), offset=partial))
    assert ":3: <start_time_utc> lacks <min>" in err
    impossible = START.replace("<day>10</day>", "<day>31</day>").replace("10</month>", "11</month>")
    _, err = error_of(tmp_path, mission_xml(waypoint("<duration>6</duration>"), offset=impossible))
    assert ":3: <start_time_utc> is not a date and time" in err


@pytest.mark.parametrize(
    "order", ["<east>{e}</east><north>{n}</north>", "<north>{n}</north><east>{e}</east>"]
)
def test_east_and_north_are_not_swapped(order: str) -> None:
    east, north = 148_000, 6_836_000  # Brest: 48.389213 N, 4.467382 W
    xml = mission_xml(
        waypoint("<duration>60</duration><depth>0</depth>" + order.format(e=east, n=north))
    )
    (w,) = convert(xml, "p.xml").mission.waypoint
    assert w.goto is not None
    assert abs(w.goto.lat_deg - 48.389213) < 1e-6 and abs(w.goto.lon_deg + 4.467382) < 1e-6
    # what the swapped reading would give is nowhere near
    swapped_lat, swapped_lon = lambert93_to_wgs84(north, east)
    assert abs(w.goto.lat_deg - swapped_lat) > 1.0 or abs(w.goto.lon_deg - swapped_lon) > 1.0


def test_a_position_outside_france_is_flagged(tmp_path: Path) -> None:
    xml = mission_xml(
        waypoint("<duration>60</duration><depth>0</depth><east>1</east><north>2</north>")
    )
    (w,) = convert(xml, "p.xml").warnings
    assert "outside Lambert-93's area of use" in w.message


def test_a_lone_east_is_named(tmp_path: Path) -> None:
    xml = mission_xml(waypoint("<duration>60</duration><depth>0</depth>\n<east>253000</east>"))
    (w,) = convert(xml, "p.xml").warnings
    assert w.line == 6
    assert "<east> without <north>" in w.message


def test_offset_is_named() -> None:
    xml = mission_xml(
        waypoint("<duration>60</duration><depth>3</depth>"),
        offset="\n<north>10</north>\n<east>20</east>",
    )
    (w,) = convert(xml, "o.xml").warnings
    assert w.line == 4
    assert "<offset> east=20, north=10" in w.message
    assert "cannot be expressed yet" in w.message


# -- duplicates and unknown elements ------------------------------------------------------


def test_duplicates_are_named_the_first_is_used() -> None:
    xml = mission_xml(
        waypoint("<duration>60</duration>\n<depth>3</depth>\n<depth>8</depth>")
        + "\n"
        + waypoint(
            "<duration>60</duration>\n<duration_since_start>500</duration_since_start>"
            "\n<depth>1</depth>"
        )
    )
    conversion = convert(xml, "d.xml")
    assert schedule(conversion.mission) == [(3.0, 60.0, False), (1.0, 440.0, False)]
    first, second = conversion.warnings
    assert first.line == 7
    assert first.message.startswith("step.0: <depth> given twice in <waypoint> (line 5)")
    assert '"3"' in first.message and '"8"' in first.message
    assert second.line == 8
    assert second.message.startswith(
        "step.1: <waypoint> has both <duration> and <duration_since_start>"
    )


def test_a_second_paths_is_named() -> None:
    xml = mission_xml(waypoint("<duration>60</duration><depth>3</depth>")).replace(
        "</mission>", "<paths><waypoint><duration>1</duration></waypoint></paths>\n</mission>"
    )
    conversion = convert(xml, "d.xml")
    assert len(conversion.mission.waypoint) == 1
    (w,) = conversion.warnings
    assert w.line == 7 and w.message.startswith("<paths> given twice in <mission>")


def test_unknown_elements_and_attributes_are_named() -> None:
    xml = mission_xml(
        '<waypoint colour="red">\n<duration>60</duration><depth>3</depth>\n<speed>2</speed>'
        "\n</waypoint>\n<pause><duration>5</duration></pause>"
    )
    conversion = convert(xml, "u.xml")
    assert [(w.line, w.message.split(" is not")[0]) for w in conversion.warnings] == [
        (5, 'attribute colour="red" of <waypoint>'),
        (7, "waypoint.0: <speed> in <waypoint>"),
        (9, "<pause> in <paths>"),
    ]


def test_a_waypoint_without_depth_is_a_surface_stop_and_named() -> None:
    conversion = convert(mission_xml(waypoint("<duration>60</duration>")), "s.xml")
    assert schedule(conversion.mission) == [(0.0, 60.0, False)]
    (w,) = conversion.warnings
    assert "has no <depth>: depth_m = 0" in w.message


def test_a_loop_of_number_zero_is_named_and_left_out() -> None:
    xml = mission_xml(
        waypoint("<duration>60</duration><depth>3</depth>")
        + '\n<loop number="0">'
        + waypoint("<duration>60</duration><depth>9</depth>")
        + "</loop>"
    )
    conversion = convert(xml, "z.xml")
    assert schedule(conversion.mission) == [(3.0, 60.0, False)]
    (w,) = conversion.warnings
    assert w.line == 6 and "number 0 runs nothing" in w.message


# -- refusals: one line, exit 2 ----------------------------------------------------------


def test_malformed_xml_is_one_line_with_its_line_number(tmp_path: Path) -> None:
    text = '<?xml version="1.0"?>\n<mission>\n<paths>\n<waypoint><duration>1</duration>\n</paths>\n'
    path, err = error_of(tmp_path, text)
    assert err == f"seabotd: error: {path}:5: malformed XML: mismatched tag (column 3)"


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ("", 1),
        ("<mission>\n<paths>\n</paths>\n</mission>\n<mission/>", 5),
        ("<mission>\n<paths a='1' a='2'/>\n</mission>", 2),
        ("<mission>\n<paths>&lol;</paths></mission>", 2),
    ],
)
def test_other_malformed_xml(tmp_path: Path, text: str, line: int) -> None:
    path, err = error_of(tmp_path, text)
    assert err.startswith(f"seabotd: error: {path}:{line}: malformed XML: ")


def test_a_dtd_is_refused_before_parsing(tmp_path: Path) -> None:
    laughs = (
        '<?xml version="1.0"?>\n<!DOCTYPE lolz [\n <!ENTITY lol "lol">\n'
        ' <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">\n]>\n'
        "<mission><paths>&lol2;</paths></mission>\n"
    )
    path, err = error_of(tmp_path, laughs)
    assert err == (
        f"seabotd: error: {path}:2: a DTD (<!DOCTYPE> or <!ENTITY>) is not accepted in a mission"
    )


def test_a_missing_file(tmp_path: Path) -> None:
    code, out, err = run([str(tmp_path / "none.xml")])
    assert (code, out) == (2, "")
    assert err == f"seabotd: error: {tmp_path / 'none.xml'}: no such file\n"


def test_a_file_over_1_mib(tmp_path: Path) -> None:
    path = tmp_path / "big.xml"
    path.write_text(mission_xml(" " * (1024 * 1024)), encoding="utf-8")
    code, _, err = run([str(path)])
    assert code == 2
    assert err == f"seabotd: error: {path}: larger than 1024 KiB: not an XML mission\n"
    with pytest.raises(XmlImportError, match="larger than 1024 KiB"):
        convert(path.read_text(encoding="utf-8"), str(path))


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("<plan>\n<paths/>\n</plan>", ":1: unknown dialect: the root element is <plan>"),
        ("<mission>\n<steps/>\n</mission>", ":1: unknown dialect: <mission> has no <paths>"),
        ("<mission>\n<paths><dive/></paths>\n</mission>", ":2: unknown dialect: <paths> has no"),
    ],
)
def test_an_unknown_dialect(tmp_path: Path, text: str, reason: str) -> None:
    _, err = error_of(tmp_path, text)
    assert reason in err


@pytest.mark.parametrize(
    ("inner", "reason"),
    [
        ("<duration>60</duration>\n<depth>-2</depth>", ":6: <depth> -2 is negative"),
        ("<duration>60</duration>\n<depth>deep</depth>", ':6: <depth> "deep" is not a number'),
        ("<duration>60</duration>\n<depth>nan</depth>", ':6: <depth> "nan" is not a number'),
        ("<duration>60</duration>\n<depth>1_0</depth>", ':6: <depth> "1_0" is not a number'),
        ("<duration>-60</duration>\n<depth>2</depth>", ":5: <duration> -60 is negative"),
        ("<duration>1h</duration>\n<depth>2</depth>", ':5: <duration> "1h" is not a number'),
        ("<duration>0</duration>\n<depth>2</depth>", ":5: <duration> must be more than 0 s"),
        ("<depth>2</depth>", ":5: <waypoint> has neither <duration> nor <duration_since_start>"),
        ("<duration>6</duration>\n<limit_velocity>-1</limit_velocity>", ":6: <limit_velocity> -1"),
    ],
)
def test_bad_values_are_refused_with_their_line(tmp_path: Path, inner: str, reason: str) -> None:
    _, err = error_of(tmp_path, mission_xml("<waypoint>" + inner + "</waypoint>"))
    assert reason in err, err


@pytest.mark.parametrize(
    ("loop", "reason"),
    [
        ('<loop number="two">', ':5: <loop> number "two" is not an integer'),
        ('<loop number="-1">', ":5: <loop> number -1 is negative"),
        (f'<loop number="{"9" * 5000}">', ":5: <loop> number "),
        ('<loop depth_increment="x">', ':5: <loop> depth_increment "x" is not a number'),
    ],
)
def test_bad_loops_are_refused(tmp_path: Path, loop: str, reason: str) -> None:
    xml = mission_xml(loop + waypoint("<duration>6</duration><depth>2</depth>") + "</loop>")
    _, err = error_of(tmp_path, xml)
    assert reason in err


def test_duration_since_start_in_a_loop_is_refused(tmp_path: Path) -> None:
    xml = mission_xml(
        '<loop number="2">\n'
        + waypoint("<duration_since_start>60</duration_since_start><depth>2</depth>")
        + "</loop>"
    )
    _, err = error_of(tmp_path, xml)
    assert ":6: <duration_since_start> in a <loop>" in err


def test_a_mission_the_model_refuses_gives_its_message(tmp_path: Path) -> None:
    # 4 m, then 2 and 0 m, then -2 m: parse_mission refuses the third repetition.
    xml = mission_xml(
        '<loop number="4" depth_increment="-2">\n'
        + waypoint("<duration>60</duration><depth>4</depth>")
        + "\n</loop>"
    )
    path, err = error_of(tmp_path, xml)
    assert err == (
        f"seabotd: error: {path}:6: step.0.step.0.depth_m: 4 m + 3 × -2 m is -2 m, above "
        "the surface, in repetition 3 of step.0 (repetitions count from 0; docs/mission.md)"
    )


def test_only_unmappable_steps_leave_no_mission(tmp_path: Path) -> None:
    xml = mission_xml(
        waypoint("<duration>43200</duration><temperature>12</temperature>", "temperature_keeping")
    )
    path, err = error_of(tmp_path, xml)
    assert "at least one waypoint is required" in err
    assert err.startswith(f"seabotd: error: {path}:")


def test_output_is_written_only_on_success(tmp_path: Path) -> None:
    bad = tmp_path / "bad.xml"
    bad.write_text("<mission>", encoding="utf-8")
    out_path = tmp_path / "out.toml"
    code, _, _ = run([str(bad), "-o", str(out_path)])
    assert code == 2 and not out_path.exists()
    assert list(tmp_path.iterdir()) == [bad]
    code, _, err = run([str(bad), "-o", str(bad)])
    assert code == 2 and "would overwrite the XML mission" in err
    assert bad.read_text(encoding="utf-8") == "<mission>"


def test_round_trip_of_the_conversion_result() -> None:
    conversion = convert(SEABOT2.read_text(encoding="utf-8"), str(SEABOT2))
    assert isinstance(conversion, Conversion)
    text = format_conversion(conversion)
    assert parse_mission(tomllib.loads(text), "again") == conversion.mission


def test_control_characters_stay_out_of_messages_and_comments(tmp_path: Path) -> None:
    xml = mission_xml(
        '<waypoint note="a&#10;b"><duration>60</duration><depth>3</depth></waypoint>',
        extra="<description>line one&#10;line\x09two&#13;</description>\n",
    )
    conversion = convert(xml, "c.xml")
    (w,) = conversion.warnings
    assert "\n" not in str(w) and 'note="a\\nb"' in w.message
    path = tmp_path / "c.toml"
    path.write_text(format_conversion(conversion), encoding="utf-8")
    assert load_mission(path) == conversion.mission
    assert "# description: line one\n# description: line\ttwo\n" in path.read_text()


def test_help_and_usage_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert mission_import_main(["--help"]) == 0
    assert capsys.readouterr().out.startswith("usage: seabotd mission import")
    assert mission_import_main([]) == 2
    assert "usage: seabotd mission import" in capsys.readouterr().err


def test_without_pyproj_the_position_is_named_in_lambert93(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import seabotd.mission.xml_import as xml_import

    def missing() -> None:
        raise ImportError("No module named 'pyproj'")

    monkeypatch.setattr(xml_import, "_lambert93", missing)
    xml = mission_xml(
        waypoint("<duration>60</duration><depth>0</depth><east>253250</east><north>6805702</north>")
    )
    (w,) = convert(xml, "p.xml").warnings
    assert "east=253250, north=6805702 (Lambert-93; no lat/lon: pyproj is not installed)" in (
        w.message
    )


# -- seabot2 temperature modes ---------------------------------------------------------------


def test_a_seabot2_temperature_profile_becomes_a_yoyo() -> None:
    xml = mission_xml(
        waypoint(
            "<duration>1800</duration><temperature_high>14.5</temperature_high>"
            "<temperature_low>11</temperature_low><depth_min>4</depth_min>"
            "<depth_max>22</depth_max><limit_velocity>0.06</limit_velocity>",
            "temperature_profile",
        ),
        extra="<description>yo-yo</description>\n",
    )
    conversion = convert(xml, "y.xml")
    assert conversion.warnings == ()
    mission = conversion.mission
    assert mission.version == 2
    (w,) = mission.waypoint
    assert (w.depth_m, w.duration_s, w.limit_velocity_m_s) == (4.0, 1800.0, 0.06)
    assert w.yoyo is not None and w.isotherm is None
    assert (w.yoyo.warm_c, w.yoyo.cold_c) == (14.5, 11.0)
    assert (w.yoyo.min_depth_m, w.yoyo.max_depth_m) == (4.0, 22.0)
    assert parse_mission(tomllib.loads(format_conversion(conversion)), "again") == mission


def test_a_seabot2_temperature_profile_in_a_loop_moves_with_the_increment() -> None:
    profile = waypoint(
        "<duration>600</duration><temperature_high>14</temperature_high>"
        "<temperature_low>11</temperature_low><depth_min>3</depth_min>"
        "<depth_max>15</depth_max>",
        "temperature_profile",
    )
    xml = mission_xml(f'<loop number="2" depth_increment="2">{profile}</loop>')
    mission = convert(xml, "l.xml").mission
    windows = [
        (w.depth_m, w.yoyo.min_depth_m, w.yoyo.max_depth_m)
        for w in mission.waypoint
        if w.yoyo is not None
    ]
    assert windows == [(3.0, 3.0, 15.0), (5.0, 5.0, 17.0)]


def test_a_seabot2_temperature_profile_without_its_window_is_left_out(tmp_path: Path) -> None:
    xml = mission_xml(
        waypoint("<duration>60</duration><depth>2</depth>", "waypoint_depth")
        + "\n"
        + waypoint(
            "<duration>600</duration><temperature_high>14</temperature_high>"
            "<temperature_low>11</temperature_low><depth_min>3</depth_min>",
            "temperature_profile",
        )
    )
    conversion = convert(xml, "n.xml")
    (w,) = conversion.warnings
    assert w.message.startswith('<temperature_profile> step (temperature_high "14"')
    assert "cannot be converted without <depth_max>" in w.message
    assert "begin 600 s earlier" in w.message
    assert [wp.depth_m for wp in conversion.mission.waypoint] == [2.0]


def test_a_seabot2_temperature_profile_the_model_refuses_names_its_line(tmp_path: Path) -> None:
    xml = mission_xml(
        waypoint(
            "<duration>600</duration><temperature_high>11</temperature_high>"
            "<temperature_low>14</temperature_low><depth_min>3</depth_min>"
            "<depth_max>15</depth_max>",
            "temperature_profile",
        )
    )
    path, err = error_of(tmp_path, xml)
    assert err == (
        f"seabotd: error: {path}:5: step.0.yoyo.warm_c: warm_c 11 °C must be above cold_c 14 °C"
    )


def test_output_never_replaces_a_device_or_a_link_and_is_readable(tmp_path: Path) -> None:
    """`-o /dev/null` as root turned the machine's /dev/null into a 0600 file; a link was
    replaced by the file; every output was 0600 (the service, another user, could not
    read it from the spool)."""
    import os
    import stat

    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    link = tmp_path / "link.toml"
    target = tmp_path / "target.toml"
    target.write_text("kept")
    link.symlink_to(target)
    for path, what in ((fifo, "not a regular file"), (link, "a symbolic link")):
        code, _, err = run([str(SEABOT1), "-o", str(path)])
        assert code == 2 and what in err, err
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and link.is_symlink()
    assert target.read_text() == "kept"
    out_path = tmp_path / "out.toml"
    old = os.umask(0o022)
    try:
        code, _, err = run([str(SEABOT1), "-o", str(out_path)])
    finally:
        os.umask(old)
    assert code == 0, err
    assert stat.S_IMODE(out_path.stat().st_mode) == 0o644


def test_an_attribute_of_a_value_is_named_not_dropped(tmp_path: Path) -> None:
    """`<duration unit="min">10</duration>` became 10 s without a word."""
    text = SEABOT1.read_text(encoding="utf-8")
    marked = text.replace("<duration>", '<duration unit="min">', 1)
    assert marked != text
    path = tmp_path / "units.xml"
    path.write_text(marked, encoding="utf-8")
    code, _, err = run([str(path)])
    assert code == 0, err
    assert 'attribute unit="min" of <duration> is not read' in err

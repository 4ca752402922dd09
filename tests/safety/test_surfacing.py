"""SurfacingMonitor: surfacing confirmed by a GNSS fix or the piston, never by a sensor
that may lie."""

from __future__ import annotations

from seabotd.safety.rules import SurfacingMonitor


def feed(monitor: SurfacingMonitor, times: range, **kw: object) -> list[tuple[bool, str]]:
    out = []
    for t in times:
        up = monitor.update(float(t), **kw)  # type: ignore[arg-type]
        out.append((up.surfaced, up.confirmed_by))
    return out


def test_piston_out_for_the_ascent_time_confirms() -> None:
    m = SurfacingMonitor(ascent_s=30.0, blind_s=300.0)
    seen = feed(m, range(0, 40), commanded_out=True, piston_out=True)
    assert seen[29] == (False, "") and seen[30] == (True, "piston out")


def test_the_clock_restarts_when_the_piston_leaves_the_out_stop() -> None:
    m = SurfacingMonitor(ascent_s=30.0, blind_s=300.0)
    feed(m, range(0, 20), commanded_out=True, piston_out=True)
    feed(m, range(20, 21), commanded_out=True, piston_out=False)
    seen = feed(m, range(21, 60), commanded_out=True, piston_out=True)
    assert seen[29] == (False, "") and seen[30] == (True, "piston out")  # t = 51


def test_an_unreadable_piston_surfaces_only_by_the_deadline() -> None:
    m = SurfacingMonitor(ascent_s=30.0, blind_s=200.0)
    seen = feed(m, range(0, 201), commanded_out=True, piston_out=None)
    assert not any(s for s, _ in seen[:200]) and seen[200] == (True, "deadline")


def test_a_trustworthy_deep_reading_outvotes_the_piston() -> None:
    m = SurfacingMonitor(ascent_s=30.0, blind_s=200.0)
    seen = feed(m, range(0, 100), commanded_out=True, piston_out=True, deep=True)
    assert not any(s for s, _ in seen)


def test_a_trustworthy_deep_reading_outvotes_the_deadline() -> None:
    """Past the deadline, deep: not up, but the deadline is said to have passed."""
    for piston_out in (None, False, True):
        m = SurfacingMonitor(ascent_s=30.0, blind_s=200.0)
        seen = feed(m, range(0, 260), commanded_out=True, piston_out=piston_out, deep=True)
        assert not any(s for s, _ in seen) and seen[-1] == (False, "deadline")


def test_nothing_is_confirmed_while_the_piston_is_not_sent_out() -> None:
    m = SurfacingMonitor(ascent_s=1.0, blind_s=2.0)
    assert not any(s for s, _ in feed(m, range(0, 10), commanded_out=False, piston_out=True))


def test_a_float_deep_with_its_piston_out_for_the_ascent_time_is_sinking() -> None:
    m = SurfacingMonitor(ascent_s=30.0, blind_s=200.0)
    seen = [m.update(float(t), True, True, deep=True).sinking for t in range(0, 40)]
    assert not any(seen[:30]) and all(seen[30:])


def test_a_fix_confirms_the_float_up_at_once_whatever_the_piston() -> None:
    """The GNSS antenna is on top of the hull: a fix is the float up, even when the
    piston board cannot say where its piston is (it used to wait for the deadline)."""
    for piston_out in (None, False, True):
        m = SurfacingMonitor(ascent_s=30.0, blind_s=300.0)
        assert m.update(0.0, True, piston_out).surfaced is False
        up = m.update(1.0, True, piston_out, fixed=True)
        assert (up.surfaced, up.confirmed_by, up.sinking) == (True, "gnss fix", False)


def test_a_fix_stays_confirmed_through_a_lost_fix_until_a_reading_says_deep() -> None:
    m = SurfacingMonitor(ascent_s=30.0, blind_s=300.0)
    m.update(0.0, True, None, fixed=True)
    # Awash in the swell, the fix comes and goes: still up.
    assert [m.update(float(t), True, None).surfaced for t in range(1, 20)] == [True] * 19
    # A trustworthy deep reading outvotes it, and the next fix has to confirm again.
    assert m.update(20.0, True, None, deep=True).surfaced is False
    assert m.update(21.0, True, None).surfaced is False
    assert m.update(22.0, True, None, fixed=True).confirmed_by == "gnss fix"


def test_a_fix_never_outvotes_a_deep_reading_nor_counts_while_not_sent_out() -> None:
    m = SurfacingMonitor(ascent_s=30.0, blind_s=300.0)
    assert m.update(0.0, True, None, deep=True, fixed=True).surfaced is False
    assert m.update(1.0, False, None, fixed=True) == m.update(2.0, False, True, fixed=True)
    assert m.update(3.0, False, True, fixed=True).surfaced is False
    # Sent out again: the fix of before the dive is not carried over.
    assert m.update(4.0, True, None).surfaced is False

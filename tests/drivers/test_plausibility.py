"""PressurePlausibility: physically possible readings only, trust re-earned after a gap."""

from __future__ import annotations

import random

from seabotd.config import PressureSensorConfig
from seabotd.drivers.bsd89 import plausibility_limits
from seabotd.drivers.plausibility import PressurePlausibility

LIMITS = plausibility_limits(PressureSensorConfig())
ATM = 101_325.0


def stream(check: PressurePlausibility, start_s: float, values: list[float]) -> list[str]:
    return [check.check(start_s + 0.2 * i, p) for i, p in enumerate(values)]


def test_a_new_stream_earns_trust_with_agreeing_readings() -> None:
    c = PressurePlausibility(LIMITS)
    reasons = stream(c, 0.0, [ATM + i for i in range(7)])
    assert [r == "" for r in reasons] == [False] * 4 + [True] * 3
    assert reasons[0].startswith("confirming (1/5")


def test_out_of_range_and_non_finite_readings_are_refused() -> None:
    c = PressurePlausibility(LIMITS)
    stream(c, 0.0, [ATM] * 5)
    assert "below the atmosphere" in c.check(1.0, 50_000.0)
    assert "beyond the sensor's range" in c.check(1.2, 650_000.0)
    assert c.check(1.4, float("nan")) == "not a number"
    assert c.check(1.6, ATM) == ""  # the reference is still recent


def test_an_impossible_jump_is_refused_a_possible_one_accepted() -> None:
    c = PressurePlausibility(LIMITS)
    stream(c, 0.0, [200_000.0] * 5)
    # 0.2 s at the float's top speed (5 kPa/s) plus the noise allowance: 1.3 kPa.
    assert c.check(1.0, 201_200.0) == ""
    assert c.check(1.2, 205_000.0).startswith("jump of +3800 Pa")


def test_garbage_never_earns_trust() -> None:
    rng = random.Random(4)
    c = PressurePlausibility(LIMITS)
    stream(c, 0.0, [ATM] * 5)
    reasons = stream(c, 1.0, [rng.uniform(0.0, 7e5) for _ in range(5_000)])
    accepted = sum(1 for r in reasons if r == "")
    # A garbage reading lands within 1.3 kPa of the last accepted one now and then (the
    # EKF's innovation gate catches those); five in a row that agree, never.
    assert accepted < 0.01 * len(reasons)


def test_after_a_gap_the_stream_must_confirm_again() -> None:
    c = PressurePlausibility(LIMITS)
    stream(c, 0.0, [ATM] * 5)
    c.miss()
    reasons = stream(c, 7.0, [ATM + 50.0] * 5)  # 6.2 s after the last reading
    assert [r == "" for r in reasons] == [False] * 4 + [True]


def test_an_intermittent_sensor_confirms_through_its_misses() -> None:
    """A third of the transfers NACKed, one reading in two lost, gaps over 1 s: a miss
    broke the chain of agreeing readings, and such a sensor was hardly ever trusted
    again (the float sank 1.3 m past a 45 m stop). Readings up to 5 s apart chain."""
    rng = random.Random(7)
    c = PressurePlausibility(LIMITS)
    stream(c, 0.0, [ATM] * 5)
    t, accepted, came = 0.8, 0, 0
    while t < 120.0:
        t += 0.2
        if rng.random() < 0.55 or 2.0 < t < 3.4:  # lost, and once for 1.4 s running
            c.miss()
            continue
        came += 1
        accepted += c.check(t, ATM + 2_000.0 * t) == ""  # sinking at 0.2 m/s
    assert accepted >= 0.9 * came


def test_garbage_between_misses_never_earns_trust() -> None:
    rng = random.Random(5)
    c = PressurePlausibility(LIMITS)
    stream(c, 0.0, [ATM] * 5)
    accepted = 0
    for i in range(5_000):
        if i % 2:
            c.miss()
        else:
            accepted += c.check(1.0 + 0.2 * i, rng.uniform(0.0, 7e5)) == ""
    assert accepted < 0.01 * 2_500

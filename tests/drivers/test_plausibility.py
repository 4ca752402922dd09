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
    reasons = stream(c, 3.0, [ATM + 50.0] * 5)
    assert [r == "" for r in reasons] == [False] * 4 + [True]

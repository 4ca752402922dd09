"""The batteries' extra load (`[sim] battery_drain_w` from `battery_drain_start_s`): a
short or a stuck heater, drained with the rest of the float's consumption."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from seabotd.config import Config
from seabotd.sim.world import SimWorld


def remaining_wh(drain_w: float, start_s: float, at_s: tuple[float, ...]) -> list[float]:
    """The stored energy of a float at rest on the surface, at each of `at_s`."""
    cfg = Config.model_validate(
        {"sim": {"battery_drain_w": drain_w, "battery_drain_start_s": start_s}}
    )
    clock = [0.0]
    world = SimWorld(cfg, lambda: clock[0])
    out = []
    for t in at_s:
        clock[0] = t
        world.advance()
        out.append(world.battery.remaining_wh)
    return out


def test_the_drain_lowers_the_stored_energy_by_its_power_times_its_time() -> None:
    times = (50.0, 100.0, 1000.0, 3600.0)
    without = remaining_wh(0.0, 0.0, times)
    drained = remaining_wh(100.0, 100.0, times)
    extra = [a - b for a, b in zip(without, drained, strict=True)]
    # Nothing before it starts; then 100 W for (t - 100) s, to within one slow step (1 s).
    assert extra[0] == 0.0 and extra[1] == pytest.approx(0.0, abs=100.0 / 3600.0)
    for t, wh in zip(times[2:], extra[2:], strict=True):
        assert wh == pytest.approx(100.0 * (t - 100.0) / 3600.0, abs=100.0 / 3600.0)
    # The electronics' own 2.5 W still drain the same.
    assert without[0] - without[-1] == pytest.approx(2.5 * 3550.0 / 3600.0, abs=0.01)


def test_a_drain_from_the_start_is_exact_per_second() -> None:
    (without,) = remaining_wh(0.0, 0.0, (600.0,))
    (drained,) = remaining_wh(360.0, 0.0, (600.0,))
    assert without - drained == pytest.approx(360.0 * 600.0 / 3600.0, abs=0.1)


def test_a_strong_drain_empties_the_packs_and_stops_there() -> None:
    (left,) = remaining_wh(1000.0, 0.0, (3600.0,))
    assert left == 0.0


@pytest.mark.parametrize(
    ("key", "value"),
    [("battery_drain_w", -1.0), ("battery_drain_w", 1000.5), ("battery_drain_start_s", -1.0)],
)
def test_a_drain_out_of_range_is_refused(key: str, value: float) -> None:
    with pytest.raises(ValidationError, match=key):
        Config.model_validate({"sim": {key: value}})

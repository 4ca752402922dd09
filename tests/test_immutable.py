import dataclasses

from seabotd.immutable import immutable
from seabotd.messages import PressureSample


@immutable
class Point:
    x: float
    y: float = 0.0


def test_the_type_checker_is_told_it_is_frozen() -> None:
    # What makes strict mypy refuse `p.x = 1.0` (CI runs it on seabotd).
    transform = immutable.__dataclass_transform__  # type: ignore[attr-defined]
    # Python 3.11 keeps frozen_default among the extra keywords; 3.12 made it a parameter.
    frozen = transform.get("frozen_default", transform["kwargs"].get("frozen_default"))
    assert frozen is True


def test_equality_hash_and_replace_are_a_frozen_dataclass_s() -> None:
    @dataclasses.dataclass(frozen=True, slots=True)
    class Frozen:
        x: float
        y: float = 0.0

    a, b = Point(1.0, 2.0), Point(1.0, 2.0)
    assert a == b and hash(a) == hash(b) == hash(Frozen(1.0, 2.0))
    assert a != Point(1.0, 3.0)
    assert {a, b} == {a}
    c = dataclasses.replace(a, y=5.0)
    assert (c.x, c.y, a.y) == (1.0, 5.0, 2.0)
    assert [f.name for f in dataclasses.fields(Point)] == ["x", "y"]


def test_bus_messages_are_immutable_dataclasses() -> None:
    assert dataclasses.is_dataclass(PressureSample)
    assert PressureSample.__hash__ is not None

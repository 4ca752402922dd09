"""`@immutable`: an immutable value type that is cheap to build.

An immutable class is a slotted dataclass that the type checker treats as frozen
(`dataclass_transform(frozen_default=True)`): strict mypy, run in CI, refuses any
assignment to a field, and `dataclasses.replace` makes a changed copy. At run time it
is a plain slotted dataclass with the frozen one's equality and hash: a frozen
dataclass sets each field through `object.__setattr__`, which makes building one about
four times slower, and the daemon builds some sixty a simulated second (bus messages,
readings, estimates).
"""

from __future__ import annotations

import dataclasses
from typing import TypeVar, dataclass_transform

T = TypeVar("T")


@dataclass_transform(frozen_default=True)
def immutable(cls: type[T]) -> type[T]:
    """The class as an immutable value (see the module docstring)."""
    return dataclasses.dataclass(slots=True, unsafe_hash=True)(cls)

"""`@immutable`: an immutable value type that is cheap to build and to encode.

An immutable class is a dataclass that the type checker treats as frozen
(`dataclass_transform(frozen_default=True)`): strict mypy, run in CI, refuses any
assignment to a field, and `dataclasses.replace` makes a changed copy. At run time it
is a plain dataclass with the frozen one's equality and hash, for speed (the daemon
builds some sixty a simulated second, and records and publishes most of them):
- not frozen: a frozen dataclass sets each field through `object.__setattr__`, which
  makes building one about four times slower;
- not slotted: orjson encodes a dataclass from its instance dict about three times
  faster than from slots (1.3 against 3.7 us for a 13-field estimate).
"""

from __future__ import annotations

import dataclasses
from typing import TypeVar, dataclass_transform

T = TypeVar("T")


@dataclass_transform(frozen_default=True)
def immutable(cls: type[T]) -> type[T]:
    """The class as an immutable value (see the module docstring)."""
    return dataclasses.dataclass(unsafe_hash=True)(cls)

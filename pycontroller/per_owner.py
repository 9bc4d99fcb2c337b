"""Data kept per owner object (an MPC law), looked up by identity.

The exact QP methods keep, for each law they have met, the matrices derived from its Hessian,
so a swap back to a known law costs a lookup. An entry is found only for the very object it
was stored for (``id`` values are reused after an object dies, so the object itself is kept
and compared).
"""

from __future__ import annotations

from typing import Generic, TypeVar

T = TypeVar("T")


class PerOwner(Generic[T]):
    """Values by owner identity, at most ``limit`` owners (all are dropped when it is reached;
    a schedule has far fewer designs, and per-step laws are not worth keeping)."""

    def __init__(self, limit: int = 64) -> None:
        self.limit = int(limit)
        self._entries: dict[int, tuple[object, T]] = {}

    def get(self, owner: object) -> T | None:
        """The value stored for ``owner``, or None."""
        ent = self._entries.get(id(owner))
        return ent[1] if ent is not None and ent[0] is owner else None

    def put(self, owner: object, value: T) -> None:
        """Store ``value`` for ``owner`` (replacing its previous one)."""
        if len(self._entries) >= self.limit:
            self._entries.clear()
        self._entries[id(owner)] = (owner, value)

"""
Map vehicle ids to rows ("slots") of per-vehicle state arrays, reusing freed rows.

Per-vehicle estimator state lives in fixed-shape numpy arrays so that one cycle is a few array
operations; this map hands out, frees and reuses their rows, and tells the owner when the
arrays have to grow.
"""

from __future__ import annotations

import numpy as np


class SlotMap:
    """Id-to-row map with a free list; the row count only grows (doubling)."""

    def __init__(self, capacity: int = 64) -> None:
        """Start with ``capacity`` free rows."""
        self.capacity = max(int(capacity), 1)
        self._slot_of: dict[int, int] = {}
        self._free = list(range(self.capacity - 1, -1, -1))

    def __len__(self) -> int:
        """Return the number of ids held."""
        return len(self._slot_of)

    def lookup(self, ids: np.ndarray) -> np.ndarray:
        """Return the rows of the given ids, -1 for unknown ids."""
        get = self._slot_of.get
        return np.fromiter((get(vid, -1) for vid in np.asarray(ids).reshape(-1).tolist()),
                           dtype=np.int64, count=np.asarray(ids).size)

    def acquire(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the rows of the ids (creating rows for new ids) and a new-id mask.

        After the call, ``capacity`` may have grown; the owner must resize its arrays to it.
        """
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        slots = self.lookup(ids)
        new = slots < 0
        for i in np.flatnonzero(new).tolist():
            if not self._free:
                old = self.capacity
                self.capacity = 2 * old
                self._free = list(range(self.capacity - 1, old - 1, -1))
            slot = self._free.pop()
            self._slot_of[int(ids[i])] = slot
            slots[i] = slot
        return slots, new

    def release(self, ids: np.ndarray) -> np.ndarray:
        """Free the rows of the given ids (unknown ids are ignored); return the freed rows."""
        freed = []
        for vid in np.asarray(ids, dtype=np.int64).reshape(-1).tolist():
            slot = self._slot_of.pop(vid, None)
            if slot is not None:
                self._free.append(slot)
                freed.append(slot)
        return np.asarray(freed, dtype=np.int64)


def grow_rows(array: np.ndarray, capacity: int,
              fill: float | int | bool | np.ndarray = 0) -> np.ndarray:
    """Return ``array`` with its first axis extended to ``capacity`` rows of ``fill`` (a row)."""
    if array.shape[0] >= capacity:
        return array
    extra = np.full((capacity - array.shape[0],) + array.shape[1:], fill, dtype=array.dtype)
    return np.concatenate([array, extra], axis=0)

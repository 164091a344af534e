"""
A dataclass of aligned per-object columns: dtype coercion, length check, selection.

The tracker objects of one message, in the road frame (:class:`ObjectFrame`) and in the map
frame (:class:`lc_predictor.road.MapObjects`), are tables of this kind; the shared base keeps
their column handling in one place.
"""

from __future__ import annotations

from dataclasses import fields
from typing import ClassVar, TypeVar

import numpy as np

T = TypeVar('T', bound='ColumnTable')


class ColumnTable:
    """Base of dataclasses whose fields are equally long 1-D columns (one entry per object)."""

    KINDS: ClassVar[dict[str, type]] = {}  # dtype of each non-float64 column

    def __post_init__(self) -> None:
        """Coerce dtypes and check that every column has one entry per object."""
        n = None
        for name in self.column_names():
            column = np.asarray(getattr(self, name),
                                dtype=self.KINDS.get(name, np.float64)).reshape(-1)
            setattr(self, name, column)
            n = column.shape[0] if n is None else n
            if column.shape[0] != n:
                raise ValueError(f'column {name!r} has {column.shape[0]} entries, expected {n}')

    def __len__(self) -> int:
        """Return the number of objects."""
        return int(self.ids.shape[0])

    def select(self: T, index: np.ndarray) -> T:
        """Return the objects picked by a mask or index array."""
        return type(self)(**{name: getattr(self, name)[index] for name in self.column_names()})

    def column_names(self) -> tuple[str, ...]:
        """Return the names of the columns (the dataclass fields; KINDS is not one)."""
        return tuple(f.name for f in fields(self))

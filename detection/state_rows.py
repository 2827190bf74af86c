"""Detector state as rows of arrays that many detectors share.

A built-in step-level detector keeps its state in `RowState` attributes, each of them row `row`
of one array of a `StateRows` store. A detector alone has a store of one row. The runner's
batch kernels (`detection.kernels`) put the detectors of a group into one store (`rows_of`),
then update them all at once on its arrays, while each detector's own methods read and write
its row: the same state, the same bits, with no loop over the detectors at every step.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class StateRows:
    """The (N, ...) arrays, by attribute name, of N detectors' `RowState`."""

    def __init__(self, detectors: Sequence[object]) -> None:
        self.detectors = list(detectors)
        self.arrays: dict[str, np.ndarray] = {}
        self.stale = False
        """True once a detector of it has moved to another store (`rows_of`)."""


class RowState:
    """An attribute held in its detector's row of a `StateRows` store: reading gives a copy of
    the row (a Python number for a scalar), writing sets the row."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj: object, owner: type | None = None):
        if obj is None:
            return self
        store, row = _bound(obj)
        value = store.arrays[self.name][row]
        return value.copy() if isinstance(value, np.ndarray) else value.item()

    def __set__(self, obj: object, value: object) -> None:
        store, row = _bound(obj)
        value = np.asarray(value)
        array = store.arrays.get(self.name)
        if array is None or array.shape[1:] != value.shape:
            if len(store.detectors) > 1:
                raise ValueError(f"{self.name} of shape {value.shape} does not fit the shared "
                                 f"rows of shape {None if array is None else array.shape[1:]}")
            array = store.arrays[self.name] = np.zeros((1, *value.shape), value.dtype)
        array[row] = value


def _bound(obj: object) -> tuple[StateRows, int]:
    """The store and row of `obj`, a store of its own the first time."""
    bound = obj.__dict__.get("_state_rows")
    if bound is None:
        bound = obj.__dict__["_state_rows"] = (StateRows([obj]), 0)
    return bound


def row_state_names(cls: type) -> list[str]:
    """The `RowState` attributes of `cls` and its bases."""
    return list(dict.fromkeys(name for klass in cls.__mro__ for name, value in vars(klass).items()
                              if isinstance(value, RowState)))


def rows_of(detectors: Sequence[object]) -> dict[str, np.ndarray]:
    """The arrays of one store holding `detectors` (of one class) as rows 0..N-1, in order: the
    store they are in if it is that, else a new one, each detector's state copied there (its
    old store is then stale)."""
    store, _ = _bound(detectors[0])
    if not store.stale and store.detectors == detectors:
        return store.arrays
    new = StateRows(detectors)
    for name in row_state_names(type(detectors[0])):
        new.arrays[name] = np.stack([np.asarray(getattr(d, name)) for d in detectors])
    for i, d in enumerate(detectors):
        _bound(d)[0].stale = True
        d.__dict__["_state_rows"] = (new, i)
    return new.arrays

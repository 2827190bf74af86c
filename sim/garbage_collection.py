"""Collecting the worlds' garbage once an episode instead of by allocation counts.

A Pymunk space is a web of reference cycles (a body holds its shapes and each shape its body; the
collision handlers hold the world that owns the space), so a discarded world built in Pymunk is
freed only by Python's cyclic garbage collector (one built in `sim._chipmunk_loops` has none, but
an episode leaves other cycles). Loops that build thousands of worlds an episode (the online
experiment at the paper's scale: one per run and policy played, and the planning forks) make
the collector run by allocation count hundreds of times an episode, each time walking every live
object: 14% of the experiment's time at 150 runs, growing with the number of worlds. One
collection per episode, with everything that existed before the loop frozen out of it, frees the
same garbage for a fraction of the cost. Collection never changes what the worlds compute.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def collect_when_told() -> Iterator[None]:
    """Inside the block (or the decorated function) the collector runs only when `gc.collect`
    is called: once per episode, when the last episode's worlds are unreferenced.

    On entry, automatic collection is switched off and every object alive is moved to the
    collector's permanent generation (`gc.freeze`), so a collection walks only what the block
    created. On exit both are undone and automatic collection is restored as it was.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()

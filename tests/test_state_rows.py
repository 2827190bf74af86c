"""Detector state as rows of shared arrays (`detection.state_rows`) and Bayes-OKR's queue."""

from collections import deque

import numpy as np
import pytest

from detection.state_rows import RowState, rows_of
from detection.step_beliefs import enqueue


class _Holder:
    belief = RowState()
    count = RowState()

    def __init__(self, belief, count):
        self.belief, self.count = belief, count


def test_a_holder_alone_keeps_its_own_copy():
    h = _Holder(np.array([0.25, 0.75]), 3)
    got = h.belief
    got[0] = 9.0  # a copy: the state stays as it was
    assert h.belief.tolist() == [0.25, 0.75] and h.count == 3 and isinstance(h.count, int)


def test_shared_rows_are_the_holders_state_both_ways():
    holders = [_Holder(np.array([i, -i], dtype=float), i) for i in range(4)]
    state = rows_of(holders)
    assert state["belief"].tolist() == [[i, -i] for i in range(4)]
    assert rows_of(holders) is state  # the same store while nothing moved
    state["belief"][2] = [7.0, 8.0]  # a kernel's write is the holder's state
    state["count"] = state["count"] + 1
    assert holders[2].belief.tolist() == [7.0, 8.0] and holders[3].count == 4
    holders[1].belief = np.array([5.0, 6.0])  # and a holder's own write is the kernel's
    assert state["belief"][1].tolist() == [5.0, 6.0]


def test_a_holder_moved_to_another_store_leaves_the_old_one_stale():
    holders = [_Holder(np.zeros(2), i) for i in range(3)]
    first = rows_of(holders)
    second = rows_of(holders[1:])
    assert second["count"].tolist() == [1, 2]
    again = rows_of(holders)  # the first store is stale: gathered anew, with today's state
    assert again is not first and again["count"].tolist() == [0, 1, 2]


def test_a_shared_row_refuses_another_shape():
    holders = [_Holder(np.zeros(2), 0), _Holder(np.zeros(2), 1)]
    rows_of(holders)
    with pytest.raises(ValueError, match="does not fit"):
        holders[0].belief = np.zeros(3)


def test_enqueue_keeps_the_last_moves_in_order_as_a_deque_does():
    rng = np.random.default_rng(3)
    length, n, groups = 5, 3, 6
    queues = [deque(maxlen=length) for _ in range(groups)]
    array, counts = np.zeros((groups, length, n)), np.zeros(groups, dtype=np.int64)
    for _ in range(30):
        added = rng.integers(0, 4, groups)  # 0 to 3 moves a queue, some steps none at all
        owner = np.repeat(np.arange(groups), added)
        moves = rng.normal(size=(len(owner), n))
        for g, move in zip(owner.tolist(), moves, strict=True):
            queues[g].append(move)
        array, counts = enqueue(array, counts, moves, owner)
        for g, q in enumerate(queues):
            assert counts[g] == len(q)
            assert array[g, :len(q)].tobytes() == np.array(list(q)).reshape(-1, n).tobytes()
            assert not array[g, len(q):].any()  # zeros after

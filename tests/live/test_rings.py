"""The per-tick rings hold exactly the last `capacity` rows, whatever waits in their batch."""

from __future__ import annotations

from collections import deque

import numpy as np
from hypothesis import given, settings, strategies as st

from app.live.rings import CountingRing, Ring

# An operation: append a row (its value), read the whole ring, or clear it.
_ops = st.lists(st.one_of(st.floats(-1e6, 1e6), st.just("read"), st.just("clear")), max_size=300)


@settings(max_examples=200, deadline=None)
@given(capacity=st.integers(1, 90), width=st.sampled_from([1, 2, 5]), ops=_ops)
def test_a_ring_reads_as_the_last_capacity_rows_in_order_at_any_point(capacity: int, width: int, ops: list[float | str]) -> None:
    ring, ref = Ring(capacity, width), deque[tuple[float, ...]](maxlen=capacity)
    for op in ops:
        if op == "read":
            assert len(ring) == len(ref)
            assert np.array_equal(ring.array(), np.array(ref, dtype=float).reshape(-1, width))
        elif op == "clear":
            ring.clear()
            ref.clear()
        else:
            row = tuple(float(op) + k for k in range(width))
            ring.append(row if width > 1 else row[0])
            ref.append(row)
        assert len(ring) == len(ref)
    assert list(ring) == list(ref)


def test_a_batch_that_wraps_past_the_end_lands_oldest_first() -> None:
    ring = Ring(capacity=Ring.BATCH + 3)
    for v in range(3 * Ring.BATCH + 1):
        ring.append(float(v))
    assert list(ring) == [(float(v),) for v in range(2 * Ring.BATCH - 2, 3 * Ring.BATCH + 1)]


def test_the_quantile_and_the_histogram_count_rows_still_waiting_in_the_batch() -> None:
    ring = CountingRing(1000, bounds=(1.0, 5.0))
    for v in (0.5, 2.0, 9.0):
        ring.append(v)
    assert ring.quantile(0.99) == 9.0 and ring.quantile(0.0) == 0.5
    assert ring.bucket_counts == [1, 1, 1] and ring.count == 3

"""services/common/heap.py: one collection, then the survivors frozen out of later passes."""

import gc
import weakref

import pytest

from services.common.heap import settle_heap

pytestmark = pytest.mark.unit


class Cycle:
    def __init__(self):
        self.me = self


def test_garbage_is_collected_and_what_lives_is_frozen():
    gc.disable()  # no collection but the one under test
    try:
        kept = [Cycle() for _ in range(100)]
        dropped = [weakref.ref(Cycle()) for _ in range(50)]  # unreachable cycles
        assert all(r() is not None for r in dropped)  # only the collector frees them
        frozen = settle_heap()
        assert all(r() is None for r in dropped)  # collected first, not frozen
        assert frozen >= len(kept)
        assert gc.get_freeze_count() == frozen
    finally:
        gc.unfreeze()
        gc.enable()

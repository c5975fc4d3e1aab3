"""A settled heap for real-time loops: no full garbage collection in the middle of one.

CPython's cyclic collector walks every tracked object of the generation it collects. Once a
process holds a trial's records (or a service its tables), a full (generation 2) pass
took 32 ms in the real-time referee, measured with gc.callbacks over the paper suite: 4
frame periods with the world, or a service, standing still. `settle_heap` collects once,
at a moment nothing waits (before a trial's clock starts, after a service's start or
reset), and then freezes what is left into the permanent generation, so later passes walk
only what was made since.
"""

import gc


def settle_heap() -> int:
    """Collect now, then move every surviving object out of the collector's way; the number
    of objects frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()

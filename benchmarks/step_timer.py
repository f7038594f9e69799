"""Timing of one component's ``do_step`` (or another method) inside a run (shared by the benchmarks; not a
benchmark itself)."""

from __future__ import annotations

import time
from collections.abc import Callable


class StepTimer:
    """Wrap ``component.do_step`` (or the method named ``method``) so that the time spent in it accumulates
    in :attr:`seconds` [s].

    ``clock`` is ``time.perf_counter`` (wall) or ``time.process_time`` (CPU of this process); set
    :attr:`seconds` to 0 to start a new block."""

    def __init__(self, component, clock: Callable[[], float] = time.perf_counter, method: str = "do_step"):
        self.seconds = 0.0
        call = getattr(component, method)

        def timed(*args):
            t0 = clock()
            out = call(*args)
            self.seconds += clock() - t0
            return out

        setattr(component, method, timed)

"""This machine's speed, printed beside the benchmarks' figures: the VM's speed varies by up to 30 % from hour to
hour, so runs compare by it."""

from __future__ import annotations

import time


def python_loop_seconds() -> float:
    """Wall time of a plain 10^7-step Python loop."""
    start = time.perf_counter()
    total = 0
    for i in range(10_000_000):
        total += i
    return time.perf_counter() - start

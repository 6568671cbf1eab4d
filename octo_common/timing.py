"""Fixed-rate scheduling on absolute deadlines, and bounded timing statistics.

The clock is passed in (a function returning nanoseconds), so the scheduler can be
tested without sleeping; the flight controller gives it ``time.monotonic_ns``.

Owns: deadline scheduling, bounded histograms, rate limits, polling.
Must not: know what is scheduled.
"""

from __future__ import annotations

import os
import select
import time

import numpy as np


class Histogram:
    """Microsecond histogram with 1 us bins up to ``limit_us`` (and an overflow bin):
    exact percentiles at that resolution in constant memory, whatever the flight length."""

    def __init__(self, limit_us: int = 20000):
        self.limit = int(limit_us)
        self.bins = [0] * (self.limit + 1)     # a list: an add costs ~0.2 us, not ~1
        self.count = 0
        self.max = 0.0
        self.total = 0.0

    def add(self, value_us: float) -> None:
        v = value_us if value_us > 0.0 else 0.0
        self.bins[int(v) if v < self.limit else self.limit] += 1
        self.count += 1
        self.total += v
        if v > self.max:
            self.max = v

    def percentile(self, p: float) -> float | None:
        """The smallest bin edge below which ``p`` percent of the samples lie (us)."""
        if self.count == 0:
            return None
        rank = max(1, int(np.ceil(p / 100.0 * self.count)))
        i = int(np.searchsorted(np.cumsum(self.bins), rank))
        return float(i + 1) if i < self.limit else round(self.max, 1)

    def summary(self) -> dict:
        return {"p50_us": self.percentile(50), "p99_us": self.percentile(99),
                "max_us": round(self.max, 1) if self.count else None,
                "mean_us": round(self.total / self.count, 2) if self.count else None,
                "samples": self.count}


class DeadlineScheduler:
    """Wakes at ``start + k * period`` (no drift): sleeps until ``spin`` before the
    deadline, then spins.  A wake later than a whole period skips the missed deadlines
    and counts them."""

    def __init__(self, period_s: float, spin_s: float, clock_ns=time.monotonic_ns,
                 sleep=time.sleep):
        self.period_ns = int(round(period_s * 1e9))
        self.spin_ns = int(round(spin_s * 1e9))
        self.clock = clock_ns
        self.sleep = sleep
        self.next_ns: int | None = None
        self.missed = 0
        self.cycles = 0

    def start(self, delay_s: float = 0.0) -> None:
        self.next_ns = self.clock() + int(delay_s * 1e9)

    def wait(self) -> tuple[int, int]:
        """Block until the next deadline; returns (deadline_ns, wake_ns)."""
        if self.next_ns is None:
            self.start()
        deadline = self.next_ns
        now = self.clock()
        remaining = deadline - now - self.spin_ns
        if remaining > 0:
            self.sleep(remaining * 1e-9)
        now = self.clock()
        while now < deadline:
            now = self.clock()
        late = now - deadline
        if late >= self.period_ns:
            skipped = late // self.period_ns
            self.missed += skipped
            deadline += skipped * self.period_ns
        self.next_ns = deadline + self.period_ns
        self.cycles += 1
        return deadline, now


def poll_readable(fds, spin_s: float, block_s: float, clock_ns=time.monotonic_ns) -> list:
    """The readable descriptors: polled without blocking for up to ``spin_s`` (waking a
    blocked process costs about a control step on a loaded machine), then a blocking
    wait of at most ``block_s``.  Between two polls the process yields its CPU, so a
    spin costs nothing to other processes that are ready to run on it (the peer of a
    lockstep flight, when both share one CPU); on a CPU of its own the yield returns at
    once."""
    if spin_s > 0.0:
        end = clock_ns() + int(spin_s * 1e9)
        while True:
            ready = select.select(fds, [], [], 0)[0]
            if ready:
                return ready
            if clock_ns() >= end:
                break
            os.sched_yield()
    try:
        return select.select(fds, [], [], block_s)[0]
    except InterruptedError:
        return []


class TokenBucket:
    """At most ``rate`` events a second on average, ``burst`` at once: :meth:`allow` says
    whether an event at ``now`` (seconds, any monotonic clock) may happen, and counts
    the ones refused in ``refused``."""

    def __init__(self, rate: float, burst: float):
        if not (rate > 0.0 and burst >= 1.0):
            raise ValueError(f"need rate > 0 and burst >= 1, got {rate}, {burst}")
        self.rate = float(rate)
        self.burst = float(burst)
        self._tokens = float(burst)
        self._t: float | None = None
        self.refused = 0

    def allow(self, now: float) -> bool:
        if self._t is not None:
            self._tokens = min(self.burst, self._tokens + (now - self._t) * self.rate)
        self._t = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        self.refused += 1
        return False

"""The loop's small timing helpers (pure)."""

import pytest

from octo_common.timing import TokenBucket


def test_a_token_bucket_passes_its_burst_then_its_rate():
    bucket = TokenBucket(rate=10.0, burst=3)
    assert [bucket.allow(0.0) for _ in range(5)] == [True, True, True, False, False]
    assert bucket.refused == 2
    assert bucket.allow(0.05) is False            # half a token back
    assert bucket.allow(0.1) is True              # one token after 0.1 s at 10 /s
    assert bucket.allow(0.1) is False
    # a long pause fills it up to the burst, no more
    assert [bucket.allow(100.0) for _ in range(4)] == [True, True, True, False]


def test_over_a_flood_the_rate_holds():
    bucket = TokenBucket(rate=20.0, burst=40)
    passed = sum(bucket.allow(i * 1e-4) for i in range(100_000))     # 10 s at 10 kHz
    assert passed == pytest.approx(40 + 20 * 10, abs=1)


@pytest.mark.parametrize("rate, burst", [(0.0, 1), (-1.0, 5), (1.0, 0.5)])
def test_a_bucket_needs_a_rate_and_a_burst(rate, burst):
    with pytest.raises(ValueError):
        TokenBucket(rate, burst)


def test_missed_periods_are_told_apart_by_cause():
    """The real-time loop on fake clocks: a period whose work takes 6 ms of CPU misses
    periods by its own work; a 7 ms gap with no CPU time (the host stopped the process)
    misses them by a host stall, and how late that wake came is kept (past the deadline
    it was meant for)."""
    from autopilot.loop import ControlLoop, LoopModules

    wall = [0]
    cpu = [0]
    ms = 1_000_000

    class Scripted(ControlLoop):
        def __init__(self):
            super().__init__(LoopModules(*[None] * 10), 0.0025, 0.0, False, 0.0, 0.1)
            self.scheduler.clock = lambda: wall[0]
            self.scheduler.sleep = lambda s: wall.__setitem__(0, wall[0] + int(s * 1e9))
            self.cpu_clock = lambda: cpu[0]
            self.k = 0

        def finished(self):
            return self.k >= 10

        def cycle(self):
            work = 6 * ms if self.k == 3 else ms // 2
            wall[0] += work
            cpu[0] += work
            if self.k == 6:
                wall[0] += 7 * ms            # stopped by the host after its work
            self.k += 1

    loop = Scripted()
    loop.run_realtime()
    assert loop.missed_by_overrun == 1          # 6 ms of work: one whole period missed
    assert loop.missed_by_host_stall == 2       # 5 ms past the next deadline: two periods
    assert loop.scheduler.missed == 3
    assert loop.host_stalls.count == 1 and 4900 <= loop.host_stalls.max <= 5100
    s = loop.stats()
    assert s["missed_by_overrun"] == 1 and s["missed_by_host_stall"] == 2


def test_a_spin_as_long_as_the_period_never_sleeps():
    """--busy-wait: the scheduler spins on the clock up to every deadline, it never calls
    sleep, and it still wakes at the deadlines, not before them."""
    from octo_common.timing import DeadlineScheduler

    now = [0]
    slept = []

    def clock():
        now[0] += 7_000                   # each read of the clock takes 7 us
        return now[0]

    sched = DeadlineScheduler(0.0025, 0.0025, clock_ns=clock, sleep=slept.append)
    sched.start()
    wakes = [sched.wait() for _ in range(5)]
    assert slept == []
    assert all(wake >= deadline for deadline, wake in wakes)
    assert [d for d, _ in wakes] == [wakes[0][0] + k * 2_500_000 for k in range(5)]
    assert sched.missed == 0

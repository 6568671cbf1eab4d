"""A sensor's time stamps checked before the filter takes its sample.

Owns: the rule that time stamps must increase, within a largest jump, unless a run of
samples agrees on a new time base.
Must not: know which sensor it guards or count what it refuses (the filter counts).
"""

from __future__ import annotations

#: Samples in a row that must agree on a jumped time base before it is taken.
TIME_RESYNC_SAMPLES = 5


class TimeGuard:
    """Accepts strictly increasing time stamps of one sensor; refuses one going
    backwards or jumping further than ``max_jump_us`` ahead, unless
    :data:`TIME_RESYNC_SAMPLES` in a row agree on the new time base."""

    __slots__ = ("last", "max_jump", "_pending")

    def __init__(self, max_jump_us: int):
        self.last: int | None = None
        self.max_jump = max_jump_us
        self._pending: list = []

    def accept(self, t: int) -> tuple[bool, bool]:
        """(accepted, resynchronised)."""
        last = self.last
        if last is None or last < t <= last + self.max_jump:
            self.last = t
            self._pending.clear()
            return True, False
        pending = self._pending
        if pending and not pending[-1] < t <= pending[-1] + self.max_jump:
            pending.clear()
        pending.append(t)
        if len(pending) >= TIME_RESYNC_SAMPLES:
            self.last = t
            pending.clear()
            return True, True
        return False, False

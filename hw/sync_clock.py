"""When the next SYNC will come, from the SYNCs seen: the drive's view of the master's grid.

The timing master sends SYNC(k) at its deadline T_0 + k P plus its own wake-up latency,
which is never negative; the counter says k (modulo 2^16, and it jumps over the periods
an overrun skipped). So the bus times lie on or above a straight line, and the earliest
time SYNC(k + n) can come is that line's value at k + n. We track

* P from a long baseline of counters and bus times (256 SYNCs: a jitter of 1 ms moves it
  by 4 us at most, typically well under one);
* the line's offset as a lower envelope: each SYNC pulls it down to itself if it came
  earlier than predicted, else it rises by ``leak`` per period, so that after a slower
  stretch it returns to the earliest arrivals within a few hundred periods.

Nothing here can move the plant back in time: the drive integrates only up to a little
before the predicted time (``hw.drive``), and counts SYNCs that still came earlier.
"""

from __future__ import annotations

import collections

#: SYNCs of the period baseline
BASELINE = 256
#: how fast the envelope rises when no SYNC comes early, s per period
LEAK_S = 1e-6
#: a counter jump beyond this many periods (or back) is a new master: start again
MAX_JUMP = 1000


class SyncClock:
    def __init__(self) -> None:
        self.period: float | None = None  #: estimated SYNC period, s
        self._k = 0  #: unwrapped counter of the last SYNC
        self._counter: int | None = None
        self._line: float | None = None  #: envelope's time at counter self._k, s
        self._hist: collections.deque[tuple[int, float]] = collections.deque(maxlen=BASELINE)
        self.restarts = 0

    def observe(self, counter: int, t: float) -> None:
        """SYNC with ``counter`` on the bus at drive time ``t`` (s)."""
        if self._counter is None:
            self._start(counter, t)
            return
        jump = (counter - self._counter) & 0xFFFF
        if jump == 0 or jump > MAX_JUMP:
            self.restarts += 1
            self._start(counter, t)
            return
        self._counter = counter
        self._k += jump
        self._hist.append((self._k, t))
        k0, t0 = self._hist[0]
        if self._k - k0 >= 16:
            self.period = (t - t0) / (self._k - k0)
        if self.period is None or self._line is None:
            self._line = t
            return
        pred = self._line + jump * (self.period + LEAK_S)
        self._line = t if t < pred else pred

    def _start(self, counter: int, t: float) -> None:
        self._counter, self._k, self._line = counter, 0, t
        self._hist.clear()
        self._hist.append((0, t))
        self.period = None

    def next_sync(self) -> float | None:
        """Earliest drive time the next SYNC is expected at, s (None: not known yet)."""
        if self.period is None or self._line is None:
            return None
        return self._line + self.period

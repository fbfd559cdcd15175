"""The drive's SYNC clock (hw/sync_clock.py): the master's grid from jittered SYNCs."""

from __future__ import annotations

import random

import pytest

from hw.sync_clock import SyncClock

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep


def test_the_grid_is_the_earliest_arrivals_through_jitter_overruns_and_counter_wrap():
    """SYNCs 20-400 us after 2 ms deadlines (a sleeping master's wake-up), some periods
    skipped (overruns), the 16-bit counter wrapping: the period to well under a
    microsecond, the predicted instant within the jitter's lowest few percent of the
    next deadline, never after most arrivals."""
    rng = random.Random(1)
    clock, P, t0 = SyncClock(), 0.002, 5.0
    k, offsets = 65000, []
    for n in range(3000):
        step = 1 if rng.random() > 0.01 else rng.randint(2, 5)  # an overrun skips periods
        pred = clock.next_sync()  # for k + 1
        k += step
        deadline = t0 + k * P
        if pred is not None and n > 300 and step == 1:
            offsets.append(pred - deadline)
        clock.observe(k & 0xFFFF, deadline + 20e-6 + rng.expovariate(1 / 80e-6))
    assert abs(clock.period - P) < 5e-7
    # arrivals are 20 us + 80 us (mean) after their deadline; the prediction stays near
    # the earliest of them
    offsets.sort()
    assert 15e-6 < offsets[len(offsets) // 2] < 45e-6 and offsets[-1] < 80e-6, (offsets[0], offsets[-1])
    assert clock.restarts == 0


def test_a_new_master_restarts_the_clock():
    clock = SyncClock()
    for k in range(100):
        clock.observe(k, 1.0 + k * 0.002)
    assert clock.next_sync() is not None
    clock.observe(5, 1.3)  # the counter went back: another master (or a restarted one)
    assert clock.restarts == 1 and clock.next_sync() is None
    for k in range(6, 40):
        clock.observe(k, 1.3 + (k - 5) * 0.001)  # at 1 kHz now
    assert abs(clock.next_sync() - (1.3 + 35 * 0.001)) < 1e-6

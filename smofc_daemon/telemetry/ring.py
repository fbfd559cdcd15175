"""A single-producer, single-consumer ring of fixed-size samples in shared memory.

The producer (the control loop) never waits and never allocates: one ``pack_into`` of
the sample into slot ``head % capacity`` and one of the new ``head``. When the consumer
falls behind by more than the capacity, the oldest samples are overwritten: the consumer
notices (``head - tail > capacity``), skips them and counts them in ``dropped``, which it
publishes in the header for the producer to report. A slot the producer may have
rewritten while the consumer copied it is discarded and counted the same way (the
consumer re-reads ``head`` after the copy), so a torn sample is never delivered.

Layout (little endian): header of 64 bytes, then ``capacity`` records of
``len(FIELDS)`` float64.

=======  =====  =====================================================
offset   type   field
=======  =====  =====================================================
0        8s     magic ``b"SMOFCRNG"``
8        Q      capacity (records)
16       Q      record size (bytes)
24       Q      head: samples written (producer)
32       Q      tail: samples consumed or dropped (consumer)
40       Q      dropped (consumer)
48       d      consumer heartbeat, CLOCK_MONOTONIC s (consumer)
56       Q      producer closed flag (producer: 1 = no more samples)
=======  =====  =====================================================

x86-64 keeps stores in program order (TSO), so a consumer that sees ``head`` also sees
the record written before it.
"""

from __future__ import annotations

import mmap
import os
import struct
import time
from pathlib import Path

import numpy as np

from smofc_daemon.core.core import RECORD

#: One record per control tick: the loop's header, the control core's per-tick record
#: (smofc_daemon.core.core.RECORD: rpm, A, V) and the loop's timing.
HEAD = (
    "k",          # tick index (SYNC counter before 16-bit wrap)
    "t",          # sample time, s (k * period)
    "wall",       # CLOCK_REALTIME at the tick, s
    "state",      # daemon state (INIT, WAIT_DRIVE, RUNNING, SAFE_STOP)
    "reason",     # SAFE_STOP reason (smofc_daemon.daemon.node.REASONS)
)
TAIL = (
    "wake_us", "exec_us", "overruns",
    "event",      # 0 none, else EVENT_CODES index
    "node",       # the axis's node ID (one record per axis and tick)
)
#: ``mode`` in the ring is the mode reported (SAFE_STOP 2 outside RUNNING, DBC CTRL_STATUS.mode)
FIELDS = HEAD + RECORD + TAIL
MAGIC = b"SMOFCRNG"
HEADER = struct.Struct("<8sQQQQQdQ")
_Q = struct.Struct("<Q")
_D = struct.Struct("<d")
OFF_HEAD, OFF_TAIL, OFF_DROPPED, OFF_BEAT, OFF_CLOSED = 24, 32, 40, 48, 56
RECORD = struct.Struct("<" + "d" * len(FIELDS))


def ring_path(run_dir: str | os.PathLike, pid: int | None = None) -> Path:
    return Path(run_dir) / f"telemetry-{pid or os.getpid()}.ring"


class RingWriter:
    """The producer side; ``push`` costs a few microseconds and never blocks."""

    def __init__(self, path: str | os.PathLike, capacity: int = 1 << 16):
        self.path = Path(path)
        self.capacity = int(capacity)
        size = HEADER.size + self.capacity * RECORD.size
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.ftruncate(fd, size)
            self._mm = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        # Touch every page now: a page first written from the loop is a page fault in the
        # hot path, and the RSS would creep up by the ring's size over its first lap.
        chunk = bytes(1 << 20)
        for off in range(0, size, len(chunk)):
            n = min(len(chunk), size - off)
            self._mm[off:off + n] = chunk[:n]
        HEADER.pack_into(self._mm, 0, MAGIC, self.capacity, RECORD.size, 0, 0, 0, 0.0, 0)
        self.head = 0

    def push(self, *values: float) -> None:
        RECORD.pack_into(self._mm, HEADER.size + (self.head % self.capacity) * RECORD.size, *values)
        self.head += 1
        _Q.pack_into(self._mm, OFF_HEAD, self.head)

    @property
    def dropped(self) -> int:
        """Samples the consumer reported lost (overwritten before it read them)."""
        return _Q.unpack_from(self._mm, OFF_DROPPED)[0]

    @property
    def consumed(self) -> int:
        """Samples the consumer has taken (read or dropped)."""
        return _Q.unpack_from(self._mm, OFF_TAIL)[0]

    @property
    def consumer_beat(self) -> float:
        return _D.unpack_from(self._mm, OFF_BEAT)[0]

    def close(self, unlink: bool = False) -> None:
        _Q.pack_into(self._mm, OFF_CLOSED, 1)
        self._mm.flush()
        if unlink:
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass


class RingReader:
    """The consumer side: ``read()`` returns the new samples as a structured array."""

    dtype = np.dtype([(f, "<f8") for f in FIELDS])

    def __init__(self, path: str | os.PathLike):
        fd = os.open(path, os.O_RDWR)
        try:
            size = os.fstat(fd).st_size
            self._mm = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        magic, cap, rec, _h, _t, _d, _b, _c = HEADER.unpack_from(self._mm, 0)
        if magic != MAGIC or rec != RECORD.size or size != HEADER.size + cap * rec:
            raise ValueError(f"{path}: not a telemetry ring of this version")
        self.capacity = cap
        self.tail = _Q.unpack_from(self._mm, OFF_TAIL)[0]
        self.dropped = _Q.unpack_from(self._mm, OFF_DROPPED)[0]
        self.head_regressions = 0  #: reads of a head behind our tail, ignored (see read)
        self._records = np.frombuffer(self._mm, dtype=self.dtype, count=cap, offset=HEADER.size)

    @property
    def closed(self) -> bool:
        return _Q.unpack_from(self._mm, OFF_CLOSED)[0] == 1

    @property
    def head(self) -> int:
        return _Q.unpack_from(self._mm, OFF_HEAD)[0]

    def discard(self, n: int) -> None:
        """Count ``n`` samples already read as dropped (nobody to deliver them to)."""
        self.dropped += n
        _Q.pack_into(self._mm, OFF_DROPPED, self.dropped)

    def read(self, limit: int | None = None) -> np.ndarray:
        cap = self.capacity
        _D.pack_into(self._mm, OFF_BEAT, time.monotonic())
        head = self.head
        tail = self.tail
        if head <= tail:
            if head < tail:
                # The producer's head never goes back. Seen once in a soak (a read of
                # head behind our tail, cause not found): taking it as the new tail made
                # the next read deliver 25,000 samples a second time. Ignore it, count it.
                self.head_regressions += 1
            return self._records[:0].copy()
        if head - tail > cap:  # overwritten before we came: lost, oldest first
            self.dropped += head - tail - cap
            tail = head - cap
        if limit is not None and head - tail > limit:
            head = tail + limit
        idx = np.arange(tail, head) % cap
        out = self._records[idx].copy()
        # whatever the producer wrote meanwhile may have overwritten the oldest slots
        # we copied: anything now more than a capacity behind head is suspect
        head2 = self.head
        torn = max(0, (head2 - cap) - tail)
        if torn:
            torn = min(torn, len(out))
            out = out[torn:]
            self.dropped += torn
        self.tail = head
        _Q.pack_into(self._mm, OFF_TAIL, self.tail)
        _Q.pack_into(self._mm, OFF_DROPPED, self.dropped)
        return out

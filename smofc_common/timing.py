"""Running timing statistics without per-tick allocation: fixed 10 us histograms.

Compiled with the core (``smofc_common.compiled``): the loop adds seven samples a tick and
a drive two (0.2 us each interpreted, a Python call; from C a native one)."""

from __future__ import annotations

from typing import Any, Final

BIN_US: Final = 10
BINS: Final = 2000  # 0 .. 20 ms; the last bin holds everything beyond
#: bins per block: a quantile walks the block totals, then one block (at most 20 + 100
#: steps), not up to 2,000 bins. The loop reads two p99s every heartbeat (CTRL_TIMING);
#: walked bin by bin, a p99 of 8 ms cost 800 steps, 6.6 ms a call in the emulated guest,
#: on the tick that sends the heartbeat
BLOCK: Final = 100


class Histogram:
    __slots__ = ("bins", "blocks", "n", "max_us")

    def __init__(self) -> None:
        self.bins: list[int] = [0] * BINS
        self.blocks: list[int] = [0] * (BINS // BLOCK)
        self.n = 0
        self.max_us = 0.0

    def add(self, us: float) -> None:
        k = int(us) // BIN_US
        k = k if 0 <= k < BINS else (BINS - 1 if k >= BINS else 0)
        self.bins[k] += 1
        self.blocks[k // BLOCK] += 1
        self.n += 1
        if us > self.max_us:
            self.max_us = us

    def percentile(self, q: float) -> float:
        """Upper edge of the bin holding the q-quantile, us (0 if empty)."""
        if self.n == 0:
            return 0.0
        target = q * self.n
        if target <= 0:
            return float(BIN_US)
        acc = 0
        for b, c in enumerate(self.blocks):
            if acc + c >= target:
                for k in range(b * BLOCK, (b + 1) * BLOCK):
                    acc += self.bins[k]
                    if acc >= target:
                        return float((k + 1) * BIN_US)
            acc += c
        return float(BINS * BIN_US)

    def summary(self) -> dict[str, Any]:
        return {"n": self.n, "p50_us": self.percentile(0.5), "p99_us": self.percentile(0.99),
                "p999_us": self.percentile(0.999), "max_us": round(self.max_us, 1)}


class LoopTiming:
    """Wake-up latency, execution time split read/update/write, period; overruns."""

    def __init__(self) -> None:
        self.wake = Histogram()
        self.read = Histogram()
        self.update = Histogram()
        self.write = Histogram()
        self.exec = Histogram()
        self.period = Histogram()
        self.cmd = Histogram()  #: SYNC sent -> VOLTAGE_CMD sent, us (the round trip included)
        self.overruns = 0
        #: overruns in which our own execution (exec, without the wait for the drive)
        #: alone took longer than a period; the rest were late wake-ups or waits
        self.overruns_exec = 0
        self.missed_cycles = 0

    def summary(self) -> dict[str, Any]:
        return {"wake": self.wake.summary(), "read": self.read.summary(), "update": self.update.summary(),
                "write": self.write.summary(), "exec": self.exec.summary(), "period": self.period.summary(),
                "sync_to_cmd": self.cmd.summary(),
                "overruns": self.overruns, "overruns_exec": self.overruns_exec, "missed_cycles": self.missed_cycles}

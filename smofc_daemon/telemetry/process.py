"""The daemon's side of telemetry: the ring it writes and the process that reads it."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from smofc_daemon.telemetry.ring import RingWriter

log = logging.getLogger("smofc.telemetry")


def _ring_dir() -> Path:
    # SMOFC_TELEMETRY_DIR (the unit sets /run/smofc), else tmpfs /dev/shm: the ring is
    # memory, the file only names it
    base = os.environ.get("SMOFC_TELEMETRY_DIR") or ("/dev/shm" if os.path.isdir("/dev/shm") else None)
    return Path(tempfile.mkdtemp(prefix="smofc-telemetry-", dir=base))  # mode 0700


class Telemetry:
    """Owns the ring and the telemetry process; reports drops and a dead consumer once."""

    def __init__(self, spec: str, capacity: int, batch: float, nice: int, can_kwargs: dict, sched_idle: bool = True,
                 axes: tuple[int, ...] = (1,)):
        self.dir = _ring_dir()
        self.ring = RingWriter(self.dir / "samples.ring", capacity)
        args = [sys.executable, "-m", "smofc_daemon.telemetry.streamer", "--ring", str(self.ring.path),
                "--rerun", spec, "--producer-pid", str(os.getpid()), "--batch", str(batch), "--nice", str(nice),
                *(["--sched-idle"] if sched_idle else []),
                "--can", json.dumps(can_kwargs), "--axes", ",".join(map(str, axes))]
        # started before the loop's real-time settings, so it inherits none of them
        self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL)
        self._reported_dropped = 0
        self._dead_reported = False
        log.info("telemetry process %d: %s", self.proc.pid, spec)

    def wait_ready(self, timeout: float, stop=lambda: False) -> bool:
        """Until the process has its sink open (its first heartbeat in the ring), so that
        its start-up is over before the loop's first deadline. Bounded: a SCHED_IDLE
        process on a saturated machine may not run for tens of seconds, and the loop must
        not wait on its logger; the samples it pushes meanwhile wait in the ring."""
        import time

        end = time.monotonic() + timeout
        while time.monotonic() < end and not stop():
            if self.ring.consumer_beat > 0:
                return True
            if self.proc.poll() is not None:
                log.warning("telemetry process exited at start (code %s); running without it", self.proc.returncode)
                return False
            time.sleep(0.05)
        if not stop():
            log.warning("telemetry process not ready after %.1f s; running without waiting for it", timeout)
        return False

    @property
    def dropped(self) -> int:
        """Samples lost: reported by the consumer, plus all unread ones if it is gone."""
        d = self.ring.dropped
        if self.proc.poll() is not None:
            d += max(0, self.ring.head - self.ring.consumed)
        return d

    def check(self) -> None:
        """From housekeeping (10 Hz): a dead consumer or the first drops, each said once."""
        if not self._dead_reported and self.proc.poll() is not None:
            self._dead_reported = True
            log.warning("telemetry process exited (code %s): samples from now on are not recorded; "
                        "the loop is not affected", self.proc.returncode)
        d = self.ring.dropped
        if d and not self._reported_dropped:
            # once: the telemetry process says why; the total is in the exit line
            log.warning("telemetry: samples are being dropped (%d so far): the viewer is gone or too slow; "
                        "the loop is not affected", d)
            self._reported_dropped = d

    def close(self, wait_s: float = 0.15) -> None:
        """No more samples; give the process ``wait_s`` to finish, then let it flush on
        its own (it exits after its final batch)."""
        self.ring.close()
        try:
            self.proc.wait(wait_s)
        except subprocess.TimeoutExpired:
            pass
        log.info("telemetry: %d samples written, %d dropped", self.ring.head, self.dropped)

    def summary(self) -> dict:
        return {"pushed": self.ring.head, "dropped": self.dropped, "pid": self.proc.pid}

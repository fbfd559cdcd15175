"""The telemetry process: ring -> Rerun, in batches, away from the control loop.

Started by ``smofc run --rerun ...`` (never by hand in normal use). Every ``batch`` s it
takes what the loop wrote into the ring, adds the true speed from DRIVE_TRUTH frames when
the (simulated) drive sends them, and sends one ``send_columns`` per entity. It exits
after a final flush when the loop closes the ring, when the loop's process is gone (a
crash: the recording is complete up to the last batch), or on SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import time

import numpy as np

from smofc_common.procs import pid_alive
from smofc_daemon.core.fdi import MODE_NAMES
from smofc_daemon.daemon.events import EVENT_CODES
from smofc_daemon.telemetry.ring import RingReader
from smofc_daemon.telemetry.rerun_sink import WEB_PORT, RerunSink, Spec

log = logging.getLogger("smofc.telemetry")


class TruthTap:
    """DRIVE_TRUTH frames off the bus, by axis and SYNC counter (simulation only)."""

    def __init__(self, can_kwargs: dict | None, axes: tuple[int, ...] = (1,)):
        self.bus = None
        self.by_counter: dict[tuple[int, int], float] = {}
        if not can_kwargs:
            return
        import can

        from smofc_protocol.protocol import Codec

        self.codec = Codec(accept={"DRIVE_TRUTH"}, node=axes[0], listen=axes)
        try:
            self.bus = can.Bus(can_filters=self.codec.can_filters(), **can_kwargs)
        except Exception as exc:  # noqa: BLE001 - telemetry must not take the stack down
            log.warning("no true speed in the recording: cannot open the bus (%s)", exc)

    def drain(self) -> None:
        if self.bus is None:
            return
        from smofc_protocol.addressing import node_of

        while (msg := self.bus.recv(timeout=0.0)) is not None:
            d = self.codec.decode(msg)
            if d is not None and d[0] == "DRIVE_TRUTH":
                self.by_counter[(node_of(msg.arbitration_id), int(d[1]["counter"]))] = float(d[1]["speed_true"])
        if len(self.by_counter) > 20000:  # keep the recent ones (counters wrap at 65536)
            for c in list(self.by_counter)[:10000]:
                del self.by_counter[c]

    def match(self, batch: np.ndarray, node: int):
        """(t, wall, w_true) of the rows of ``batch`` (one axis's, ``node``) with a true speed."""
        if not self.by_counter:
            return None
        ks = batch["k"].astype(np.int64) & 0xFFFF
        hit = [(i, self.by_counter.pop((node, int(c)))) for i, c in enumerate(ks) if (node, int(c)) in self.by_counter]
        if not hit:
            return None
        rows = np.fromiter((i for i, _ in hit), dtype=np.int64)
        return batch["t"][rows], batch["wall"][rows], np.fromiter((w for _, w in hit), dtype=np.float64)

    def close(self) -> None:
        if self.bus is not None:
            self.bus.shutdown()


def stream(ring_path: str, spec: Spec, producer_pid: int, batch_s: float, can_kwargs: dict | None,
           axes: tuple[int, ...] = (1,)) -> int:
    stop = False

    def _stop(_sig, _frm):
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the daemon; it closes the ring
    ring = RingReader(ring_path)
    try:
        sink = RerunSink(spec, axes=axes)
    except Exception as exc:  # noqa: BLE001 - one line for the operator; the loop runs without us
        log.error("telemetry: cannot open %s: %s", spec, exc)
        return 1
    tap = TruthTap(can_kwargs, axes)
    ring.read(limit=0)  # the first heartbeat: the loop waits for it before it starts
    log.info("telemetry: %s%s", spec, f" ({sink.url})" if sink.url else "")
    if sink.server is not None:
        log.info("telemetry: Rerun server pid %d, web viewer http://%s:%d", sink.server.pid,
                 spec.arg or "127.0.0.1", WEB_PORT)
    receiver_up = True
    next_probe = 0.0
    sent = 0
    try:
        while True:
            last = stop or ring.closed or not pid_alive(producer_pid)
            tap.drain()
            batch = ring.read()
            now = time.monotonic()
            if now >= next_probe:  # at most once a second: a connect() when not local
                next_probe = now + 1.0
                up = sink.alive()
                if up != receiver_up:
                    receiver_up = up
                    if up:
                        log.info("telemetry: the Rerun viewer/server is back; streaming again")
                    else:
                        log.warning("telemetry: the Rerun viewer/server is gone (%s); samples are counted as "
                                    "dropped until it is back; the loop is not affected", sink.url or spec)
            if len(batch) and not receiver_up:
                ring.discard(len(batch))
                batch = batch[:0]
            if len(batch):
                for node in axes:
                    rows = batch[batch["node"] == node] if len(axes) > 1 else batch
                    cols = {f: rows[f] for f in rows.dtype.names}
                    sink.send(cols, tap.match(rows, node), node)
                    for row in rows[rows["event"] != 0]:
                        code = int(row["event"])
                        text = _event_text(code, row)
                        sink.event(float(row["t"]), float(row["wall"]), text, "INFO" if code in (2, 4) else "WARN",
                                   node)
                sent += len(batch)
                if spec.mode == "save":
                    sink.flush(1.0)  # a crash of the loop loses at most one batch
            if last:
                break
            time.sleep(batch_s)
    finally:
        sink.close()
        tap.close()
        try:
            os.unlink(ring_path)  # the loop has closed it or is gone
            os.rmdir(os.path.dirname(ring_path))
        except OSError:
            pass
        log.info("telemetry: %d samples sent, %d dropped", sent, ring.dropped)
        if ring.head_regressions:
            log.warning("telemetry: the ring's head read behind our tail %d times (ignored)", ring.head_regressions)
    return 0


def _event_text(code: int, row) -> str:
    from smofc_daemon.daemon.supervision import REASONS

    name = EVENT_CODES[code] if 0 <= code < len(EVENT_CODES) else f"event {code}"
    if name == "safe_stop":
        r = int(row["reason"])
        why = REASONS[r] if 0 <= r < len(REASONS) else r
        return f"SAFE_STOP at t = {row['t']:.3f} s (tick {int(row['k'])}): {why}; 0 V"
    return (f"{name} at t = {row['t']:.3f} s (tick {int(row['k'])}): residual {row['residual']:.2f} rpm, "
            f"threshold {row['threshold']:.2f} rpm, feedback "
            f"{MODE_NAMES[int(row['mode'])] if 0 <= row['mode'] < len(MODE_NAMES) else '?'}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m smofc_daemon.telemetry.streamer")
    ap.add_argument("--ring", required=True)
    ap.add_argument("--rerun", required=True)
    ap.add_argument("--producer-pid", type=int, required=True)
    ap.add_argument("--batch", type=float, default=0.1)
    ap.add_argument("--nice", type=int, default=10)
    ap.add_argument("--sched-idle", action="store_true")
    ap.add_argument("--can", default="", help="JSON can.Bus keyword arguments (for DRIVE_TRUTH)")
    ap.add_argument("--axes", default="1", help="the axes' node IDs, comma-separated")
    a = ap.parse_args(argv)
    # SCHED_IDLE before anything else (threads the SDK starts inherit it): this process
    # runs only on CPU time the loop and the drive leave over; its start-up alone (import
    # of the SDK, its runtime threads) stalled the loop for 54 ms under plain nice.
    idle = False
    if a.sched_idle:
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            idle = True
        except (OSError, AttributeError):
            pass
    if not idle:
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # not the loop's FIFO (systemd unit)
        except (OSError, AttributeError):
            pass
        try:
            os.nice(a.nice - os.nice(0))
        except OSError:
            pass
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s", stream=sys.stderr)
    return stream(a.ring, Spec.parse(a.rerun), a.producer_pid, a.batch, json.loads(a.can) if a.can else None,
                  tuple(int(n) for n in a.axes.split(",")))


if __name__ == "__main__":
    raise SystemExit(main())

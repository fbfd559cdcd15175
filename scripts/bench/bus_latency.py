"""One-way latency and loss between two processes: our localbus against python-can-remote.

Both transports are measured in the same run, through python-can's own API, so the
ratio is meaningful even on a noisy VM. Phase 1 sends 2,000 frames at 1 kHz, each
carrying its CLOCK_MONOTONIC send time; the receiver process subtracts that from its
own clock after ``bus.recv`` returns (so python-can's receive path is included).
The floor is the same pacing over one bare SOCK_SEQPACKET hop with no python-can on
either side: what this VM's scheduler costs by itself.
Phase 2 sends 10,000 sequenced frames at 5,000 frames/s and counts what is lost or
out of order.

Usage: python scripts/bench/bus_latency.py [--frames 2000] [--no-remote]
Prints JSON. python-can-remote is installed into the venv if missing (bench only).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import time

import can

MARK_START, MARK_END, LAT, SEQ = 0x7F0, 0x7F1, 0x100, 0x101


def _pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def receiver(iface: str, channel: str) -> None:
    bus = can.Bus(interface=iface, channel=channel)
    print("ready", flush=True)
    lat, seq = [], []
    while True:
        m = bus.recv(timeout=30)
        if m is None or m.arbitration_id == MARK_END:
            break
        if m.arbitration_id == LAT:
            (sent,) = struct.unpack("<q", m.data)
            lat.append((time.monotonic_ns() - sent) / 1e3)
        elif m.arbitration_id == SEQ:
            seq.append(struct.unpack("<I", m.data[:4])[0])
    bus.shutdown()
    print(json.dumps({"lat_us": lat, "seq": seq}), flush=True)


def _paced(bus, n, rate, make):
    t = time.monotonic()
    for k in range(n):
        bus.send(make(k))
        t += 1.0 / rate
        d = t - time.monotonic()
        if d > 0:
            time.sleep(d)


def measure(iface: str, channel: str, frames: int, env: dict) -> dict:
    rx = subprocess.Popen([sys.executable, __file__, "--role", "recv", "--iface", iface, "--channel", channel],
                          stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert rx.stdout.readline().strip() == "ready"
        bus = can.Bus(interface=iface, channel=channel)
        time.sleep(0.5)  # let both ends see each other
        for _ in range(20):  # warm-up
            bus.send(can.Message(arbitration_id=MARK_START, is_extended_id=False))
        time.sleep(0.2)
        _paced(bus, frames, 1000.0, lambda k: can.Message(
            arbitration_id=LAT, data=struct.pack("<q", time.monotonic_ns()), is_extended_id=False))
        time.sleep(0.2)
        n_seq = 10000
        # 10 frames per 2 ms tick, as a loop would send them
        t = time.monotonic()
        for k in range(n_seq):
            bus.send(can.Message(arbitration_id=SEQ, data=struct.pack("<I", k), is_extended_id=False))
            if k % 10 == 9:
                t += 0.002
                d = t - time.monotonic()
                if d > 0:
                    time.sleep(d)
        time.sleep(1.0)
        bus.send(can.Message(arbitration_id=MARK_END, is_extended_id=False))
        out = json.loads(rx.stdout.readline())
        bus.shutdown()
    finally:
        if rx.poll() is None:
            rx.wait(timeout=30)
    lat, seq = out["lat_us"], out["seq"]
    in_order = all(b > a for a, b in zip(seq, seq[1:]))
    return {
        "frames": frames,
        "received": len(lat),
        "p50_us": round(_pct(lat, 0.50), 1),
        "p99_us": round(_pct(lat, 0.99), 1),
        "p999_us": round(_pct(lat, 0.999), 1),
        "max_us": round(max(lat), 1),
        "mean_us": round(statistics.mean(lat), 1),
        "lost_at_5000fps": n_seq - len(set(seq)),
        "in_order_at_5000fps": in_order,
    }


def bare_receiver(path: str) -> None:
    """The kernel floor: one SOCK_SEQPACKET hop, blocking recv, no python-can."""
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    srv.bind(path)
    srv.listen(1)
    print("ready", flush=True)
    conn, _ = srv.accept()
    lat = []
    while (d := conn.recv(64)) and d != b"end":
        lat.append((time.monotonic_ns() - struct.unpack("<q", d)[0]) / 1e3)
    print(json.dumps({"lat_us": lat}), flush=True)


def measure_bare(frames: int, env: dict) -> dict:
    path = os.path.join(env["SMOFC_BUS_DIR"], "bare.sock")
    rx = subprocess.Popen([sys.executable, __file__, "--role", "bare", "--channel", path],
                          stdout=subprocess.PIPE, text=True, env=env)
    assert rx.stdout.readline().strip() == "ready"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    s.connect(path)
    t = time.monotonic()
    for _ in range(frames):
        s.send(struct.pack("<q", time.monotonic_ns()))
        t += 0.001
        if (d := t - time.monotonic()) > 0:
            time.sleep(d)
    s.send(b"end")
    lat = json.loads(rx.stdout.readline())["lat_us"]
    rx.wait(timeout=10)
    return {"frames": frames, "p50_us": round(_pct(lat, 0.5), 1), "p99_us": round(_pct(lat, 0.99), 1),
            "p999_us": round(_pct(lat, 0.999), 1), "max_us": round(max(lat), 1)}


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--role", default="bench")
    ap.add_argument("--iface")
    ap.add_argument("--channel")
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--no-remote", action="store_true")
    a = ap.parse_args()
    if a.role == "recv":
        receiver(a.iface, a.channel)
        return 0
    if a.role == "bare":
        bare_receiver(a.channel)
        return 0
    env = os.environ.copy()
    env["SMOFC_BUS_DIR"] = tempfile.mkdtemp(prefix="smofc-bench-")
    os.environ["SMOFC_BUS_DIR"] = env["SMOFC_BUS_DIR"]
    result = {"bare-seqpacket-floor": measure_bare(a.frames, env),
              "localbus": measure("localbus", "bench", a.frames, env)}
    fl = result["bare-seqpacket-floor"]
    result["ratio_localbus_over_floor"] = {k: round(result["localbus"][k] / fl[k], 2) for k in ("p50_us", "p99_us")}
    if not a.no_remote:
        try:
            import can_remote  # noqa: F401
        except ImportError:
            subprocess.run([sys.executable, "-m", "pip", "install", "-q", "python-can-remote"], check=True)
        port = _free_port()
        server = subprocess.Popen([sys.executable, "-m", "can_remote", "-i", "virtual", "-c", "bench",
                                   "-H", "127.0.0.1", "-p", str(port)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        try:
            time.sleep(2.0)
            result["python-can-remote"] = measure("remote", f"ws://127.0.0.1:{port}/", a.frames, env)
        finally:
            server.terminate()
            server.wait(timeout=10)
        r = result["python-can-remote"]
        lb = result["localbus"]
        result["ratio_remote_over_localbus"] = {k: round(r[k] / lb[k], 2) for k in ("p50_us", "p99_us", "max_us")}
    result["target"] = {"localbus_p99_us_below": 150, "lost_at_5000fps": 0}
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

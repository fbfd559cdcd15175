"""The host-local bus, between real processes (python-can API only)."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import textwrap
import threading
import time

import can
import pytest

from tests.support.common import ROOT, wait_for


def _child(code: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code), *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=os.environ.copy())


SENDER = """
import sys, time, can, struct
ch, n, rate = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
bus = can.Bus(interface="localbus", channel=ch)
# wait for the receiver to be there
deadline = time.monotonic() + 10
while bus.peer_count == 0 and time.monotonic() < deadline:
    bus.send(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False)); time.sleep(0.01)
bus.send(can.Message(arbitration_id=0x7FE, data=b"", is_extended_id=False))
t = time.monotonic(); batch = max(1, int(rate * 0.002))
for k in range(n):
    bus.send(can.Message(arbitration_id=0x100 + (k % 16), data=struct.pack("<I", k), is_extended_id=False))
    if (k + 1) % batch == 0:
        t += batch / rate
        d = t - time.monotonic()
        if d > 0: time.sleep(d)
print(bus.tx_dropped)
bus.shutdown()
"""


def test_no_frame_lost_at_5000_per_second_and_order_kept(bus_env, channel):
    """10,000 frames at 5,000 frames/s from another process: all arrive, in order."""
    rx = can.Bus(interface="localbus", channel=channel)
    p = _child(SENDER, channel, "10000", "5000")
    got = []
    try:
        deadline = time.monotonic() + 60
        started = False
        while len(got) < 10000 and time.monotonic() < deadline:
            m = rx.recv(timeout=1.0)
            if m is None:
                continue
            if m.arbitration_id == 0x7FE:
                started = True
            elif started and 0x100 <= m.arbitration_id < 0x110:
                got.append(int.from_bytes(m.data, "little"))
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
        rx.shutdown()
    assert p.returncode == 0, err
    assert int(out.strip()) == 0, "the sender had to drop frames"
    assert got == list(range(10000))


def test_every_node_sees_every_other_nodes_frames(bus_env, channel):
    a = can.Bus(interface="localbus", channel=channel)
    b = can.Bus(interface="localbus", channel=channel)
    c = can.Bus(interface="localbus", channel=channel, receive_own_messages=True)
    try:
        for n, bus in enumerate((a, b, c)):
            bus.send(can.Message(arbitration_id=0x10 + n, data=bytes([n]), is_extended_id=False))
        seen = {}
        for name, bus in (("a", a), ("b", b), ("c", c)):
            ids = []
            while (m := bus.recv(timeout=0.3)) is not None:
                ids.append((m.arbitration_id, m.is_rx))
                assert m.timestamp > 0 and m.channel == channel
            seen[name] = sorted(ids)
        assert seen["a"] == [(0x11, True), (0x12, True)]
        assert seen["b"] == [(0x10, True), (0x12, True)]
        # c asked for its own frames: it gets its own with is_rx False
        assert seen["c"] == [(0x10, True), (0x11, True), (0x12, False)]
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_filters_are_honoured(bus_env, channel):
    a = can.Bus(interface="localbus", channel=channel)
    b = can.Bus(interface="localbus", channel=channel, can_filters=[{"can_id": 0x180, "can_mask": 0x7F0}])
    try:
        for i in (0x080, 0x181, 0x200, 0x18F):
            a.send(can.Message(arbitration_id=i, is_extended_id=False))
        ids = []
        while (m := b.recv(timeout=0.3)) is not None:
            ids.append(m.arbitration_id)
        assert ids == [0x181, 0x18F]
    finally:
        a.shutdown()
        b.shutdown()


def test_channel_outlives_nodes_and_nodes_join_any_time(bus_env, channel):
    a = can.Bus(interface="localbus", channel=channel)
    a.send(can.Message(arbitration_id=1, is_extended_id=False))  # nobody there: not an error
    a.shutdown()
    b = can.Bus(interface="localbus", channel=channel)
    c = can.Bus(interface="localbus", channel=channel)
    try:
        c.send(can.Message(arbitration_id=2, is_extended_id=False))
        m = b.recv(timeout=1.0)
        assert m is not None and m.arbitration_id == 2
        d = can.Bus(interface="localbus", channel=channel)  # joins late
        try:
            b.send(can.Message(arbitration_id=3, is_extended_id=False))
            assert d.recv(timeout=1.0).arbitration_id == 3
            assert c.recv(timeout=1.0).arbitration_id == 3
        finally:
            d.shutdown()
        b.send(can.Message(arbitration_id=4, is_extended_id=False))  # d has left: not an error
        assert c.recv(timeout=1.0).arbitration_id == 4
    finally:
        b.shutdown()
        c.shutdown()


LISTENER = """
import sys, can, time
bus = can.Bus(interface="localbus", channel=sys.argv[1])
print("up", flush=True)
while True:
    bus.recv(timeout=1.0)
"""


def test_a_killed_peer_disturbs_nobody_and_its_socket_is_cleaned(bus_env, channel):
    a = can.Bus(interface="localbus", channel=channel)
    b = can.Bus(interface="localbus", channel=channel)
    p = _child(LISTENER, channel)
    try:
        assert p.stdout.readline().strip() == b"up"
        chan_dir = bus_env / channel
        assert wait_for(lambda: len(list(chan_dir.glob("*.sock"))) == 3, 5.0)
        a.send(can.Message(arbitration_id=5, is_extended_id=False))
        assert wait_for(lambda: a.peer_count == 2, 2.0)
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        # Its socket file stays behind (no clean-up on SIGKILL) until a sender notices.
        for k in range(5):
            a.send(can.Message(arbitration_id=6, data=bytes([k]), is_extended_id=False))
        got = [b.recv(timeout=1.0) for _ in range(6)]
        assert [m.arbitration_id for m in got] == [5, 6, 6, 6, 6, 6]
        time.sleep(0.15)  # past the periodic rescan
        a.send(can.Message(arbitration_id=7, is_extended_id=False))
        assert wait_for(lambda: len(list(chan_dir.glob("*.sock"))) == 2, 2.0)
        assert a.peer_count == 1
        assert a.tx_dropped == 0
    finally:
        if p.poll() is None:
            p.kill()
        a.shutdown()
        b.shutdown()


def test_bus_directory_is_private(bus_env, channel):
    a = can.Bus(interface="localbus", channel=channel)
    try:
        for d in (bus_env, bus_env / channel):
            assert stat.S_IMODE(os.stat(d).st_mode) == 0o770
        (sock,) = (bus_env / channel).glob("*.sock")
        assert stat.S_IMODE(os.stat(sock).st_mode) == 0o660
    finally:
        a.shutdown()
    assert not list((bus_env / channel).glob("*.sock")), "a clean shutdown removes its socket"


def test_bad_channel_name_and_oversize_frame_are_refused(bus_env):
    with pytest.raises(can.CanInitializationError):
        can.Bus(interface="localbus", channel="../etc")
    a = can.Bus(interface="localbus", channel="ok")
    try:
        with pytest.raises(can.CanOperationError):
            a.send(can.Message(arbitration_id=1, data=bytes(9), is_extended_id=False, check=False))
        with pytest.raises(can.CanOperationError):
            a.send(can.Message(arbitration_id=0x800, is_extended_id=False, check=False))
    finally:
        a.shutdown()


def test_python_can_finds_the_plugin():
    assert "localbus" in can.interfaces.VALID_INTERFACES


def test_published_filters_spare_the_receiver(bus_env, channel):
    """A node's can_filters are honoured by the senders: frames it would drop are not
    sent to it at all (counted in tx_filtered), so it is never woken for them."""
    a = can.Bus(interface="localbus", channel=channel)
    b = can.Bus(interface="localbus", channel=channel, can_filters=[{"can_id": 0x180, "can_mask": 0x7F0}])
    c = can.Bus(interface="localbus", channel=channel)
    try:
        for _ in range(5000):  # more than b's link could hold if they were sent
            a.send(can.Message(arbitration_id=0x200, is_extended_id=False))
        a.send(can.Message(arbitration_id=0x181, is_extended_id=False))
        assert a.tx_filtered == 5000 and a.tx_dropped > 0  # c does not read: its link overflows
        m = b.recv(timeout=1.0)
        assert m is not None and m.arbitration_id == 0x181
        assert b.recv(timeout=0.1) is None
        b.set_filters(None)  # withdrawn: everything again
        time.sleep(0.15)
        a.send(can.Message(arbitration_id=0x200, is_extended_id=False))
        assert b.recv(timeout=1.0).arbitration_id == 0x200
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_send_with_a_timeout_waits_for_a_late_reader_and_without_one_drops(bus_env, channel):
    """timeout None/0 (the control loop's sends) never waits: a full receiver loses the
    frame, counted. timeout > 0 waits for room (back-pressure), so a reader that is late
    but reads gets every frame; one that never reads costs the sender that timeout, then
    the frame is dropped and counted."""
    a = can.Bus(interface="localbus", channel=channel)
    b = can.Bus(interface="localbus", channel=channel)
    try:
        n = 0
        while a.tx_dropped == 0:  # fill b's link without waiting
            a.send(can.Message(arbitration_id=0x200, data=[n & 0xFF], is_extended_id=False))
            n += 1
        held = n - 1
        t0 = time.monotonic()
        a.send(can.Message(arbitration_id=0x201, is_extended_id=False), timeout=0.2)  # b never reads
        assert time.monotonic() - t0 >= 0.2 and a.tx_dropped == 2

        # a reader that drains meanwhile: every frame sent with a timeout reaches it
        got = []

        def reader():  # starts reading only once the sender is already waiting
            t_end = time.monotonic() + 20.0
            time.sleep(0.1)
            while len(got) < held + 1000 and time.monotonic() < t_end:
                m = b.recv(timeout=0.1)
                if m is not None:
                    got.append(m.arbitration_id)
        t = threading.Thread(target=reader)
        t.start()
        for _ in range(1000):
            a.send(can.Message(arbitration_id=0x202, is_extended_id=False), timeout=5.0)
        t.join(30)
        assert a.tx_dropped == 2  # none more
        assert got.count(0x200) == held and got.count(0x202) == 1000
    finally:
        a.shutdown()
        b.shutdown()


def test_raw_frames_and_messages_are_the_same_frames(bus_env, channel):
    """The real-time path's raw API (send_frame / recv_frame, through FrameIO) and
    python-can's Messages move the same frames in the same order, filters honoured the
    same way; FrameIO's generic path (any python-can bus: SocketCAN on a rig) gives the
    same tuples as the native one."""
    from smofc_common.frameio import F_EXT, F_OWN, F_RTR, FrameIO

    flt = [{"can_id": 0x180, "can_mask": 0x7FF, "extended": False}, {"can_id": 0x200, "can_mask": 0x700}]
    a = can.Bus(interface="localbus", channel=channel)
    rx = {n: can.Bus(interface="localbus", channel=channel, can_filters=flt) for n in ("native", "generic", "msg")}
    own = can.Bus(interface="localbus", channel=channel, receive_own_messages=True, can_filters=flt)
    try:
        tx = FrameIO(a)
        assert tx.native
        sent = [(0x180, b"\x01\x02"), (0x181, b"x"), (0x2AB, bytes(8)), (0x080, b"")]
        for arb, data in sent:
            tx.send(arb, data)
        a.send(can.Message(arbitration_id=0x180, is_extended_id=True, data=b"e"))  # extended: not the exact filter
        a.send(can.Message(arbitration_id=0x200, is_remote_frame=True, dlc=3, is_extended_id=False))
        FrameIO(own).send(0x180, b"me")

        def frames(io):
            out = []
            while (f := io.recv(0.3)) is not None:
                out.append(f[1:])
            return out

        native = frames(FrameIO(rx["native"]))
        generic = frames(FrameIO(rx["generic"], native=False))
        msgs = []
        while (m := rx["msg"].recv(timeout=0.3)) is not None:
            msgs.append((m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, bytes(m.data)))
        want = [(0x180, 0, b"\x01\x02"), (0x2AB, 0, bytes(8)), (0x200, F_RTR | (3 << 8), b""), (0x180, 0, b"me")]
        assert native == want
        assert generic == want
        assert msgs == [(0x180, False, False, 2, b"\x01\x02"), (0x2AB, False, False, 8, bytes(8)),
                        (0x200, False, True, 3, b""), (0x180, False, False, 2, b"me")]
        assert FrameIO(own).recv(0.3)[1:] == (0x180, F_OWN, b"me")
        assert not any(f[1] & F_EXT for f in native)
    finally:
        for bus in (a, own, *rx.values()):
            bus.shutdown()


def test_a_node_that_maintains_takes_joins_at_maintain_never_inside_a_send(bus_env, channel):
    """The real-time loops call maintain() after each tick's writes: membership work (a
    directory read, connects, filter files) never lands inside one of their sends. A tool
    that never calls it has joins seen in its sends, as python-can users expect."""
    a = can.Bus(interface="localbus", channel=channel)
    tool = can.Bus(interface="localbus", channel=channel)
    b = c = None
    try:
        a.maintain()
        b = can.Bus(interface="localbus", channel=channel)
        time.sleep(0.05)  # past the stat interval: a would have seen the join in a send
        a.send_frame(0x100, b"1")
        assert b.recv_frame(0.2) is None  # not yet a peer of a: no scan inside the send
        a.maintain()
        a.send_frame(0x100, b"2")
        assert b.recv_frame(1.0)[3] == b"2"
        c = can.Bus(interface="localbus", channel=channel)
        time.sleep(0.05)
        tool.send_frame(0x101, b"t")  # the tool never maintains: it finds c in its send
        assert c.recv_frame(1.0)[3] == b"t"
    finally:
        for bus in (a, tool, b, c):
            if bus is not None:
                bus.shutdown()


def test_frames_sent_together_arrive_in_one_record_in_order_each_filtered(bus_env, channel):
    """send_frames: one record per receiver holding the frames its filters take, in
    order, one bus time; the receiver gets them as separate frames, python-can's API too.
    A record that is not made of whole frames is counted malformed and dropped whole."""
    import socket as _s

    from smofc_common.frameio import FrameIO

    tx = can.Bus(interface="localbus", channel=channel)
    a = can.Bus(interface="localbus", channel=channel,
                can_filters=[{"can_id": 0x180, "can_mask": 0x7FE, "extended": False}])
    b = can.Bus(interface="localbus", channel=channel)
    try:
        time.sleep(0.2)
        FrameIO(tx).send_many([(0x180, b"enc"), (0x181, b"cur"), (0x190, b"truth")])
        got_a = [FrameIO(a).recv(0.5) for _ in range(2)]
        assert [(f[1], f[3]) for f in got_a] == [(0x180, b"enc"), (0x181, b"cur")]
        assert got_a[0][0] == got_a[1][0]  # one bus time
        assert FrameIO(a).recv(0.1) is None
        msgs = [b.recv(0.5) for _ in range(3)]
        assert [(m.arbitration_id, bytes(m.data)) for m in msgs] == [
            (0x180, b"enc"),
            (0x181, b"cur"),
            (0x190, b"truth"),
        ]
        assert tx.tx_filtered == 1  # 0x190 not sent to a
        # a record with a frame and half of another: malformed, nothing of it delivered
        link = next(s for n, s in tx._peers.items() if n == b._name)
        from smofc_localbus.bus import WIRE_HEADER
        rec = WIRE_HEADER.pack(time.time(), 0x100, 0, 2) + b"ok" + WIRE_HEADER.pack(time.time(), 0x101, 0, 8) + b"short"
        link.send(rec, _s.MSG_DONTWAIT)
        assert b.recv(0.3) is None and b.rx_malformed == 1
    finally:
        for bus in (tx, a, b):
            bus.shutdown()

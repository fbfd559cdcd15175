"""The local bus and SocketCAN (vcan0) behave alike where the stack relies on them, seen
through the loops' own frame path (:class:`smofc_common.frameio.FrameIO`):

* timestamps: a frame's stamp is the time it entered the bus (CLOCK_REALTIME), and it
  does not move when the receiver reads it late (the drive integrates to that time);
* filters: a node gets the ids its filters take and nothing else;
* error frames pass every id filter, go to the bus health (never to the code above)
  and bus-off lasts until the controller says it restarted;
* receive_own_messages: a node that asks gets its own frames marked F_OWN; frames of
  other nodes are never F_OWN (on vcan0 every frame is "created on this host": the
  defect that made the drive drop every SYNC), and a node that does not ask gets none.

The localbus case runs everywhere; the socketcan case needs vcan0 (the guest)."""

from __future__ import annotations

import time

import can
import pytest

from smofc_common.frameio import CAN_ERR_BUSOFF, CAN_ERR_RESTARTED, F_OWN, FrameIO

FILTER = [{"can_id": 0x123, "can_mask": 0x7FF, "extended": False}]


def _buses(kind: str, channel: str):
    """(a: filtered to 0x123 and asking for its own frames, b: a plain node)."""
    if kind == "localbus":
        kw = {"interface": "localbus", "channel": channel}
    else:
        kw = {"interface": "socketcan", "channel": "vcan0"}
    a = can.Bus(can_filters=FILTER, receive_own_messages=True, **kw)
    b = can.Bus(**kw)
    return a, b


def _drain(io: FrameIO, seconds: float) -> list:
    out, end = [], time.monotonic() + seconds
    while (fr := io.recv(max(0.0, end - time.monotonic()))) is not None:
        out.append(fr)
    return out


@pytest.fixture(params=["localbus", pytest.param("socketcan", marks=pytest.mark.vcan)])
def transport(request, bus_env, channel):
    if request.param == "socketcan":
        request.getfixturevalue("vcan0")
    a, b = _buses(request.param, channel)
    yield request.param, FrameIO(a), FrameIO(b)
    a.shutdown()
    b.shutdown()


def test_stamps_are_bus_entry_times_that_do_not_move_when_read_late(transport):
    kind, a, b = transport
    _drain(a, 0.05)
    t_before = time.time()
    b.send(0x123, b"\x01")
    t_after = time.time()
    time.sleep(0.2)  # read late: the stamp must still say when the frame entered the bus
    fr = a.recv(1.0)
    assert fr is not None and fr[1] == 0x123 and fr[3] == b"\x01"
    # a kernel stamp is taken between the two clock reads (a few us of slack for the
    # stamp's own clock read on the receive path)
    assert t_before - 1e-3 <= fr[0] <= t_after + 1e-3, (kind, fr[0] - t_before, t_after - t_before)


def test_filters_take_only_their_ids_and_error_frames_pass_them(transport):
    kind, a, b = transport
    _drain(a, 0.05)
    b.send(0x124, b"\x02")  # not in a's filter
    b.send(0x123, b"\x03")
    b.bus.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, is_extended_id=False, data=bytes(8)))
    b.send(0x123, b"\x04")
    got = _drain(a, 0.5)
    assert [(f[1], f[3]) for f in got] == [(0x123, b"\x03"), (0x123, b"\x04")], (kind, got)
    # the error frame went to the bus health, not to the caller; bus-off until restarted
    assert a.health.error_frames == 1 and a.health.bus_off and a.lost
    b.bus.send(can.Message(arbitration_id=CAN_ERR_RESTARTED, is_error_frame=True, is_extended_id=False,
                           data=bytes(8)))
    assert _drain(a, 0.3) == [] and a.health.error_frames == 2 and not a.lost


def test_own_frames_only_when_asked_and_marked_and_others_never_marked(transport):
    kind, a, b = transport
    _drain(a, 0.05)
    _drain(b, 0.05)
    b.send(0x123, b"\x05")  # another node's frame: never F_OWN (on vcan0 it is "local")
    a.send(0x123, b"\x06")  # a's own, and a asked for its own
    got_a = _drain(a, 0.5)
    assert sorted((f[3], bool(f[2] & F_OWN)) for f in got_a) == [(b"\x05", False), (b"\x06", True)], (kind, got_a)
    got_b = _drain(b, 0.5)
    # b did not ask for its own frames: it has a's, unmarked, and not its own
    assert [(f[3], f[2] & F_OWN) for f in got_b] == [(b"\x06", 0)], (kind, got_b)

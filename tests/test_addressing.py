"""Node addressing (smofc_protocol/addressing.py): ID = base + node, the DBC of N nodes
rendered from the one template, and what the codec refuses of frames not its own."""

from __future__ import annotations

import subprocess
import sys

import cantools
import pytest

from smofc_protocol.addressing import (BROADCAST, DBC_PATH, MAX_NODE, NODE_MASK, NODE_OR_ALL, TEMPLATE_PATH,
                                       addressing, render_dbc)
from smofc_protocol.protocol import EVERY_NODE, PROTOCOL_VERSION, Codec, node_frames_for

TEMPLATE = cantools.database.load_file(str(TEMPLATE_PATH))


@pytest.mark.lockstep
def test_every_function_owns_one_block_of_32_ids_and_node_0_is_never_a_node():
    bases = sorted(m.frame_id for m in TEMPLATE.messages)
    assert all(b & NODE_MASK == 0 for b in bases)  # base + node never carries into the next block
    assert len(set(bases)) == len(bases)
    assert all(b + MAX_NODE <= 0x7FF for b in bases)  # 11-bit standard IDs
    kinds = {m.name: addressing(m) for m in TEMPLATE.messages}
    assert kinds["SYNC"] == BROADCAST and kinds["CTRL_COMMAND"] == NODE_OR_ALL
    # arbitration: every axis's command beats every axis's samples, which beat every heartbeat
    c = Codec()
    worst_cmd = max(c.frame_id("VOLTAGE_CMD", n) for n in EVERY_NODE)
    best_sample = min(c.frame_id(name, n) for name in ("DRIVE_ENCODER", "DRIVE_CURRENT") for n in EVERY_NODE)
    assert c.frame_id("SYNC", 1) < c.frame_id("CTRL_COMMAND", 0) < worst_cmd < best_sample
    assert max(c.frame_id("DRIVE_CURRENT", n) for n in EVERY_NODE) < c.frame_id("DRIVE_HEARTBEAT", 1)


@pytest.mark.lockstep
def test_the_kept_dbc_is_the_template_rendered_for_8_nodes():
    assert DBC_PATH.read_text() == render_dbc(8), "python scripts/gen_docs.py renders it again"


@pytest.mark.lockstep
@pytest.mark.parametrize("nodes", [1, 3, MAX_NODE])
def test_the_rendered_dbc_has_each_per_node_message_once_per_node_with_the_template_s_signals(nodes):
    db = cantools.database.load_string(render_dbc(nodes), database_format="dbc")
    by_id = {m.frame_id: m for m in db.messages}
    for t in TEMPLATE.messages:
        a = addressing(t)
        ids = [t.frame_id] if a != 1 else []
        ids += [t.frame_id + n for n in range(1, nodes + 1)] if a != BROADCAST else []
        for i in ids:
            m = by_id.pop(i)
            assert m.name == (t.name if i == t.frame_id else f"{t.name}_N{i - t.frame_id}")
            assert [(s.name, s.start, s.length, s.scale, s.minimum, s.maximum, s.choices) for s in m.signals] == \
                [(s.name, s.start, s.length, s.scale, s.minimum, s.maximum, s.choices) for s in t.signals]
            assert m.comment == t.comment and m.length == t.length
    assert not by_id  # nothing else


@pytest.mark.lockstep
def test_render_refuses_a_node_count_out_of_range_in_one_line():
    for bad in (0, MAX_NODE + 1):
        r = subprocess.run([sys.executable, "-m", "smofc_protocol.addressing", "--nodes", str(bad)],
                           capture_output=True, text=True)
        assert r.returncode == 2 and r.stderr.strip().endswith(f"nodes {bad}: allowed 1 .. {MAX_NODE}"), r.stderr
    with pytest.raises(ValueError, match="not a node ID"):
        Codec(node=0)


@pytest.mark.lockstep
def test_a_codec_speaks_as_its_node_and_counts_other_nodes_frames():
    c2 = Codec(accept={"DRIVE_ENCODER", "CTRL_COMMAND"}, node=2)
    assert c2.ids["DRIVE_ENCODER"] == 0x182 and c2.ids["SYNC"] == 0x080 and c2.ids["CTRL_COMMAND"] == 0x0A2
    enc = Codec(node=3).encode("DRIVE_ENCODER", position=0, speed_meas=1.0, counter=7)
    assert enc.arbitration_id == 0x183 and c2.decode(enc) is None and c2.errors["unknown_node"] == 1
    # a CTRL_COMMAND to all (its base) and to node 2 are both node 2's
    tool = Codec()
    for to in (0, 2):
        m = tool.encode("CTRL_COMMAND", to=to, command=2, target=0)
        assert c2.decode(m) == ("CTRL_COMMAND", {"command": 2, "target": 0})
    assert tool.encode("CTRL_COMMAND", to=5, command=2, target=0).arbitration_id == 0x0A5
    assert c2.decode(tool.encode("CTRL_COMMAND", to=5, command=2, target=0)) is None
    assert c2.errors["unknown_node"] == 2


@pytest.mark.lockstep
def test_a_heartbeat_names_its_protocol_and_node_and_another_one_is_counted_not_taken():
    c1 = Codec(accept={"DRIVE_HEARTBEAT"})
    hb = dict(state=1, error_flags=0, watchdog_trips=0, fault_kind=0, uptime=1.0)
    m = c1.encode("DRIVE_HEARTBEAT", **hb)
    assert c1.decode(m)[1]["protocol"] == PROTOCOL_VERSION and c1.decode(m)[1]["node"] == 1
    assert c1.decode(c1.encode("DRIVE_HEARTBEAT", **hb, protocol=PROTOCOL_VERSION - 1)) is None
    assert c1.errors["protocol_mismatch"] == 1
    wrong = c1.encode("DRIVE_HEARTBEAT", **hb, node=4)  # on node 1's ID, naming node 4
    assert wrong.arbitration_id == 0x701 and c1.decode(wrong) is None and c1.errors["node_mismatch"] == 1


def test_a_tool_hears_every_node_and_the_node_of_each_frame(bus_env, channel):
    import can

    listener = can.Bus(interface="localbus", channel=channel)
    sender = can.Bus(interface="localbus", channel=channel)
    try:
        for n in (1, 2, 9):
            sender.send(Codec(node=n).encode("CTRL_STATUS", mode=0, omega_hat=float(n), residual=0.0, threshold=0.0,
                                             counter=n))
        sender.send(Codec().encode("SYNC", counter=1))
        got = list(node_frames_for(listener, Codec(listen=EVERY_NODE), 0.3))
    finally:
        listener.shutdown()
        sender.shutdown()
    assert [(name, node, v.get("omega_hat")) for name, node, v in got] == [
        ("CTRL_STATUS", 1, 1.0), ("CTRL_STATUS", 2, 2.0), ("CTRL_STATUS", 9, 9.0), ("SYNC", 0, None)]

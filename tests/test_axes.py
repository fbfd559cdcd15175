"""Several axes on one SYNC, in exact time (smofc_daemon/daemon/axes.py): each axis its own
core and supervisor, stop_together, ESTOP to all, CLEAR to one node or all, duplicate node
IDs, and nothing misattributed between axes."""

from __future__ import annotations

import logging

import pytest

from smofc_common.config import ConfigError, from_dict
from smofc_daemon.core.fdi import ESTIMATED, SENSOR
from smofc_daemon.daemon.config import DaemonConfig
from smofc_daemon.daemon.supervision import REASONS, RUNNING, SAFE_STOP
from tests.support.axes_harness import AxesHarness

pytestmark = pytest.mark.lockstep

ESTOP_ALL = (0, "CTRL_COMMAND", dict(command=2, target=0))


def clear(node: int = 0):
    return (node, "CTRL_COMMAND", dict(command=1, target=0))


def three(**loop) -> AxesHarness:
    cfg = from_dict(DaemonConfig, {"loop": loop, "axes": [{"node": 1}, {"node": 2}, {"node": 3}]})
    h = AxesHarness(cfg)
    h.run(cfg.loop.start_ticks + 2)
    assert set(h.states().values()) == {RUNNING}, h.states()
    return h


def reason(h: AxesHarness, n: int) -> str:
    return REASONS[h.by_node[n].reason]


def test_each_axis_answers_every_sync_on_its_own_ids_and_nothing_crosses():
    h = three()
    h.sent.clear()
    h.run(500)
    cmds = [(k, n, v) for k, n, name, v in h.sent if name == "VOLTAGE_CMD"]
    syncs = [k for k, _n, name, _v in h.sent if name == "SYNC"]
    assert len(syncs) == 500  # one SYNC a tick for all
    for n in (1, 2, 3):
        mine = [(k, v) for k, m, v in cmds if m == n]
        # one command per SYNC per axis, with that SYNC's counter, enabled
        assert [k for k, _ in mine] == syncs and all(v["counter"] == k & 0xFFFF and v["enable"] for k, v in mine)
        nd = h.by_node[n]
        assert nd.counters.stale_frames == 0 and nd.counters.missed_samples == 0
        assert nd.codec.decoded["DRIVE_ENCODER"] == nd.codec.decoded["DRIVE_CURRENT"] == nd.counters.syncs
    # the heartbeats name their axis (the codec stamps node and protocol)
    hb = {n: v for _k, n, name, v in h.sent if name == "CTRL_HEARTBEAT"}
    assert {n: v["node"] for n, v in hb.items()} == {1: 1, 2: 2, 3: 3}
    assert not any(h.axes.other.errors.values())


def test_an_abrupt_fault_on_node_2_switches_node_2_only_within_two_samples(caplog):
    caplog.set_level(logging.INFO, logger="smofc.daemon")
    h = three()
    h.run(1500)  # past the default's 3 s commissioning window (rls.commissioning_s)
    h.drives[2].offset_rpm = 200.0
    switched = None
    for i in range(50):
        h.tick()
        if switched is None and h.by_node[2].core.mode == ESTIMATED:
            switched = i + 1
    assert switched is not None and switched <= 2, switched  # the paper: within two samples
    assert h.by_node[1].core.mode == SENSOR and h.by_node[3].core.mode == SENSOR
    assert h.by_node[1].counters.detections == h.by_node[3].counters.detections == 0
    # the log says which axis switched (three axes: each line names its own)
    said = [r.getMessage() for r in caplog.records if " at tick " in r.getMessage()]
    assert said and all(m.startswith("axis 2: detection at tick ") for m in said), said


@pytest.mark.parametrize("together", [False, True])
def test_a_killed_drive_stops_its_axis_or_all_as_stop_together_says(together):
    h = three(stop_together=together)
    h.drives[3].silent = True
    ticks = 0
    while h.by_node[3].state == RUNNING:
        h.tick()
        ticks += 1
    assert ticks == h.cfg.loop.missing_limit  # missing_limit ticks without samples
    assert reason(h, 3) == "samples_missing"
    k_stop = h.k - 1
    if together:
        # in the same tick, reason axis_stopped, every command of that tick 0 V and off
        assert h.states() == {1: SAFE_STOP, 2: SAFE_STOP, 3: SAFE_STOP}
        assert reason(h, 1) == reason(h, 2) == "axis_stopped"
        last = {n: v for k, n, name, v in h.sent if name == "VOLTAGE_CMD" and k == k_stop}
        assert all(v["enable"] == 0 and v["voltage"] == 0.0 for v in last.values()), last
    else:
        assert h.states() == {1: RUNNING, 2: RUNNING, 3: SAFE_STOP}
    h.run(200)
    assert h.states()[3] == SAFE_STOP and (h.states()[1] == SAFE_STOP) == together


def test_the_followers_recover_after_the_axis_that_stopped_and_never_before_it():
    h = three(auto_recover=True)
    h.drives[3].silent = True
    h.run(h.cfg.loop.missing_limit + 5)
    assert set(h.states().values()) == {SAFE_STOP}
    before = [len(nd.transitions) for nd in h.nodes]
    h.run(300)  # far longer than start_ticks: the followers wait for axis 3, not one transition
    assert set(h.states().values()) == {SAFE_STOP} and [len(nd.transitions) for nd in h.nodes] == before
    h.drives[3].silent = False
    k3 = k1 = None
    for _ in range(400):
        h.tick()
        if k3 is None and h.by_node[3].state == RUNNING:
            k3 = h.k
        if k1 is None and h.by_node[1].state == RUNNING:
            k1 = h.k
    assert k3 is not None and k1 is not None and k1 >= k3, (k1, k3)
    assert set(h.states().values()) == {RUNNING}


def test_estop_stops_every_axis_and_clear_takes_one_node_or_all():
    h = three(stop_together=False)
    h.tick(extra=[ESTOP_ALL])
    assert set(h.states().values()) == {SAFE_STOP} and {reason(h, n) for n in (1, 2, 3)} == {"estop"}
    h.tick(extra=[clear(2)])  # to node 2 only
    h.run(h.cfg.loop.start_ticks + 2)
    assert h.states() == {1: SAFE_STOP, 2: RUNNING, 3: SAFE_STOP}
    h.tick(extra=[clear()])  # to all
    h.run(h.cfg.loop.start_ticks + 2)
    assert set(h.states().values()) == {RUNNING}


def test_with_stop_together_a_clear_of_all_releases_the_followers_with_the_axis():
    h = three()  # auto_recover off: every stop latches, the followers' too
    h.drives[3].silent = True
    h.run(h.cfg.loop.missing_limit + 5)
    h.drives[3].silent = False
    h.run(100)
    assert set(h.states().values()) == {SAFE_STOP} and all(nd.latched for nd in h.nodes)
    h.tick(extra=[clear()])
    h.run(h.cfg.loop.start_ticks + 3)
    assert set(h.states().values()) == {RUNNING}


def test_a_second_drive_on_node_2_is_reported_and_stops_the_machine():
    from smofc_daemon.daemon.node import DUPLICATE_TICKS

    h = three()
    h.tick(duplicate=2)
    h.tick()  # one stray second answer: counted, not a stop
    assert set(h.states().values()) == {RUNNING} and h.by_node[2].counters.duplicate_answers == 2
    h.run(DUPLICATE_TICKS - 1, duplicate=2)
    assert set(h.states().values()) == {RUNNING}
    h.tick(duplicate=2)  # the third tick in a row
    assert reason(h, 2) == "duplicate_node" and h.by_node[2].latched
    assert h.by_node[2].counters.duplicate_answers == 2 * (DUPLICATE_TICKS + 1)  # its encoder and current answers
    assert reason(h, 1) == reason(h, 3) == "axis_stopped"
    assert h.by_node[1].counters.duplicate_answers == 0


def test_each_axis_runs_its_own_core_settings_and_the_rest_from_the_top_level():
    cfg = from_dict(DaemonConfig, {"core": {"fdi": {"threshold_rpm": 30.0}},
                                   "axes": [{"node": 1}, {"node": 4, "core": {"fdi": {"threshold_rpm": 45.0}}},
                                            {"node": 7, "core": {"preset": "paper"}}]})
    h = AxesHarness(cfg)
    h.run(cfg.loop.start_ticks + 200)
    st = {n: v for _k, n, name, v in h.sent if name == "CTRL_STATUS"}
    # the same motor in the same state: the thresholds in force differ by what the configs do
    assert st[4]["threshold"] - st[1]["threshold"] == pytest.approx(15.0, abs=0.15)
    assert h.by_node[7].cfg.core.preset == "paper" and h.by_node[4].cfg.core.model == h.by_node[1].cfg.core.model


def test_frames_of_other_nodes_and_extended_frames_are_counted_and_ignored():
    h = three()
    from smofc_protocol.protocol import Codec

    m = Codec(node=9).encode("DRIVE_ENCODER", position=0, speed_meas=5000.0, counter=h.k & 0xFFFF)
    h.axes.on_frame(m.arbitration_id, bytes(m.data), 0, h.t_ns)
    h.axes.on_frame(0x181, bytes(8), 1, h.t_ns)  # F_EXT: node 1's encoder ID, but extended
    assert h.axes.other.errors["unknown_node"] == 1 and h.by_node[1].codec.errors["extended"] == 1
    h.run(5)
    assert set(h.states().values()) == {RUNNING} and h.by_node[1].counters.stale_frames == 0


def test_an_axes_config_is_refused_in_one_line_naming_the_key():
    with pytest.raises(ConfigError, match=r"^axes\[1\]\.node: 2 is not allowed \(allowed: a node no other axis"):
        from_dict(DaemonConfig, {"axes": [{"node": 2}, {"node": 2}]})
    with pytest.raises(ConfigError, match=r"^axes\[0\]\.core\.fdi\.bogus: unknown key"):
        from_dict(DaemonConfig, {"axes": [{"node": 2, "core": {"fdi": {"bogus": 1}}}]})
    with pytest.raises(ConfigError, match=r"^axes\[0\]\.node: 32 is out of range"):
        from_dict(DaemonConfig, {"axes": [{"node": 32}]})
    with pytest.raises(ConfigError, match=r"^axes\[0\]\.core\.period_s: 0\.001 is not allowed"):
        from_dict(DaemonConfig, {"axes": [{"node": 1, "core": {"period_s": 0.001}}]})

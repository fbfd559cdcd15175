"""Start a real `smofc drive` process on a test's private channel."""

from __future__ import annotations

from smofc_common.config import deep_merge
from tests.conftest import SMOFC, write_config
from tests.helpers import BusNode

NO_FRICTION = {"friction": {"Tc": 0.0, "Ts": 0.0}, "ripple": []}


#: The test process plays the controller in plain Python next to the drive and the CLI
#: on two cores; a 20 ms stall of the test is possible, so tests that are not about the
#: watchdog give it more room. Its 20 ms default is tested with exact times in process
#: (tests/test_drive_node.py) and over the bus with a margin (test_watchdog_...).
TEST_CMD_TIMEOUT = 0.5


def start_drive(procs, tmp_path, channel: str, extra: dict | None = None, name: str = "drive"):
    """Start the drive and return (process, node) once its first heartbeat is heard."""
    base = {"can": {"interface": "localbus", "channel": channel}, "drive": {"cmd_timeout": TEST_CMD_TIMEOUT}}
    cfg = deep_merge(base, extra or {})
    path = write_config(tmp_path, f"{name}.yaml", cfg)
    node = BusNode(channel)
    p = procs.start(SMOFC + ["drive", "--config", str(path)], name=name)
    hb = node.wait_for("DRIVE_HEARTBEAT", timeout=15.0)
    if hb is None:
        node.close()
        raise AssertionError(f"drive sent no heartbeat; log: {open(p.log_path).read()[-2000:]}")
    return p, node

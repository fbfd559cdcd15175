"""Process helpers shared by the bus and the telemetry process."""

from __future__ import annotations

import subprocess
from typing import Any

import os


def pid_alive(pid: int) -> bool:
    """Does process ``pid`` exist (ours or another user's)?"""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def terminate(p: subprocess.Popen[Any], timeout: float) -> None:
    """SIGTERM a child (a ``subprocess.Popen``) still running, give it ``timeout`` s to stop
    cleanly (the stack's nodes end at 0 V and write their stats on SIGTERM), then SIGKILL."""
    import signal
    import subprocess

    if p is None or p.poll() is not None:
        return
    p.send_signal(signal.SIGTERM)
    try:
        p.wait(timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()

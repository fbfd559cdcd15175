"""sd_notify(3) written directly on $NOTIFY_SOCKET (the sdnotify package swallows errors).

A missing NOTIFY_SOCKET means "not under systemd": every call is then a no-op. A send
that fails is reported once through the logger, never raised into the loop.
"""

from __future__ import annotations

import logging
import os
import socket

log = logging.getLogger("smofc.sdnotify")


class Notifier:
    def __init__(self, address: str | None = None):
        addr = address if address is not None else os.environ.get("NOTIFY_SOCKET")
        self.address = None
        self._sock = None
        self._failed = False
        if addr:
            # "@name" is an abstract socket (a leading NUL byte on Linux)
            self.address = "\0" + addr[1:] if addr.startswith("@") else addr
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.setblocking(False)
        usec = os.environ.get("WATCHDOG_USEC")
        pid = os.environ.get("WATCHDOG_PID")
        self.watchdog_usec = int(usec) if usec and usec.isdigit() and (not pid or pid == str(os.getpid())) else 0

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, text: str) -> bool:
        if self._sock is None or self.address is None:
            return False
        try:
            self._sock.sendto(text.encode(), self.address)
            return True
        except OSError as exc:
            if not self._failed:
                log.warning("sd_notify to %r failed: %s", self.address, exc)
                self._failed = True
            return False

    def ready(self, status: str = "") -> bool:
        return self.notify("READY=1\n" + (f"STATUS={status}\n" if status else ""))

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def status(self, status: str) -> bool:
        return self.notify(f"STATUS={status}")

    def stopping(self) -> bool:
        return self.notify("STOPPING=1")

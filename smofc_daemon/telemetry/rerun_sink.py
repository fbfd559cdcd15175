"""Rerun output of the control signals: sinks, entities, the blueprint. One code path for
the daemon's telemetry process and the lockstep simulator.

Spec (``--rerun`` / ``telemetry.rerun``): ``off``, ``spawn`` (a native viewer),
``connect[=URL]`` (a running viewer or server; default ``rerun+http://127.0.0.1:9876/proxy``),
``serve[=HOST]`` (start a gRPC server + web viewer bound to HOST, default 127.0.0.1),
``save=FILE.rrd`` (a complete recording).

Timelines: ``sample_time`` (duration, s: the SYNC counter times the period) and
``wall_time`` (timestamp). Entities and their units: ``speed/{ref,measured,estimate,true}``
rpm, ``residual/{residual,threshold}`` rpm, ``current/{i_ref,i}`` A, ``voltage/V`` V,
``mode/{feedback,state}``, ``sliding/{sigma_w,sigma_i}``, ``timing/{wake_us,exec_us}`` us,
``timing/overruns``, and ``events`` (text log: detections, re-admissions, SAFE_STOP).
With several axes each has these under ``axis<node>/`` (``axis2/speed/measured``) and the
blueprint a tab per axis; one axis keeps the paths above.
"""

from __future__ import annotations

import logging
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smofc_daemon.core.core import RECORD
from smofc_protocol.protocol import choice_names

log = logging.getLogger("smofc.telemetry")

#: entity path -> ring/signal field
SCALARS = {
    "speed/ref": "w_ref", "speed/measured": "w_meas", "speed/estimate": "w_hat",
    "residual/residual": "residual", "residual/threshold": "threshold",
    "current/i_ref": "i_ref", "current/i": "i", "voltage/V": "V",
    "mode/feedback": "mode", "mode/state": "state",
    "sliding/sigma_w": "sigma_w", "sliding/sigma_i": "sigma_i",
    "timing/wake_us": "wake_us", "timing/exec_us": "exec_us", "timing/overruns": "overruns",
}
# a record field without a place above still streams, under core/<name>
SCALARS.update({f"core/{name}": name for name in RECORD if name not in SCALARS.values()})
TRUE_SPEED = "speed/true"


def _legend(name: str, message: str, signal: str) -> str:
    """A coded series' legend from its DBC value table: 'state (0 INIT, 1 WAIT_DRIVE, ...)'."""
    return f"{name} (" + ", ".join(f"{k} {v}" for k, v in enumerate(choice_names(message, signal))) + ")"


#: entity -> (name, RGB, width px): the paper's figures draw reference, measured, true and
#: estimated speed apart; the threshold is the line the residual must stay under
STYLE = {
    "speed/ref": ("reference", (120, 120, 120), 2.0), "speed/measured": ("measured", (31, 119, 180), 1.5),
    "speed/estimate": ("estimate", (214, 39, 40), 1.5), "speed/true": ("true", (44, 160, 44), 1.5),
    "residual/residual": ("residual", (148, 103, 189), 1.5), "residual/threshold": ("threshold", (255, 127, 14), 2.0),
    "current/i_ref": ("i_ref", (120, 120, 120), 1.5), "current/i": ("i", (31, 119, 180), 1.5),
    "voltage/V": ("V", (31, 119, 180), 1.5),
    "mode/feedback": (_legend("feedback", "CTRL_STATUS", "mode"), (214, 39, 40), 2.0),
    "mode/state": (_legend("state", "CTRL_HEARTBEAT", "state"), (120, 120, 120), 2.0),
    "sliding/sigma_w": ("sigma_w", (31, 119, 180), 1.0), "sliding/sigma_i": ("sigma_i", (214, 39, 40), 1.0),
    "timing/wake_us": ("wake-up", (31, 119, 180), 1.0), "timing/exec_us": ("execution", (214, 39, 40), 1.0),
    "timing/overruns": ("overruns", (120, 120, 120), 1.5),
}
EVENTS = "events"
DEFAULT_CONNECT = "rerun+http://127.0.0.1:9876/proxy"
GRPC_PORT, WEB_PORT = 9876, 9090


class SpecError(ValueError):
    pass


@dataclass(frozen=True)
class Spec:
    mode: str  #: off, spawn, connect, serve, save
    arg: str = ""

    @classmethod
    def parse(cls, text: str) -> "Spec":
        mode, _, arg = str(text).partition("=")
        if mode not in ("off", "spawn", "connect", "serve", "save"):
            raise SpecError(f"{text!r} is not allowed (off, spawn, connect[=URL], serve[=HOST], save=FILE.rrd)")
        if mode == "save" and not arg:
            raise SpecError(f"{text!r}: save needs a file, save=FILE.rrd")
        if mode in ("off", "spawn") and arg:
            raise SpecError(f"{text!r}: {mode} takes no argument")
        return cls(mode, arg)

    def __str__(self) -> str:
        return self.mode + (f"={self.arg}" if self.arg else "")


def prefix(axes: tuple[int, ...], node: int) -> str:
    """The entity prefix of ``node``'s signals: none with one axis, ``axis<node>/`` with several."""
    return "" if len(axes) <= 1 else f"axis{node}/"


def blueprint(axes: tuple[int, ...] = (1,)):
    """Speed (ref, measured, estimate, true), residual with threshold, currents, voltage,
    mode, timing, events; with several axes one tab each."""
    import rerun.blueprint as rrb

    def axis_view(node: int, name: str | None = None):
        p = "/" + prefix(axes, node)
        return rrb.Vertical(
            rrb.TimeSeriesView(origin=p + "speed", name="speed (rpm)"),
            rrb.TimeSeriesView(origin=p + "residual", name="residual and threshold (rpm)"),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin=p + "current", name="current (A)"),
                rrb.TimeSeriesView(origin=p + "voltage", name="voltage (V)"),
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin=p + "mode", name="mode / state"),
                rrb.TimeSeriesView(origin=p + "timing", name="loop timing (us)"),
                rrb.TextLogView(origin=p + "events", name="events"),
            ),
            row_shares=[3, 2, 2, 2],
            name=name,
        )

    top = axis_view(axes[0]) if len(axes) <= 1 else rrb.Tabs(*(axis_view(n, f"axis {n}") for n in axes))
    return rrb.Blueprint(
        top,
        rrb.TimePanel(timeline="sample_time", play_state="following", state="collapsed"),
        collapse_panels=True,
    )


class RerunSink:
    """A recording stream on one sink; ``send`` takes a batch of samples as columns."""

    def __init__(self, spec: Spec, app_id: str = "smofc", recording_id: str | None = None,
                 axes: tuple[int, ...] = (1,)):
        import rerun as rr

        self.rr = rr
        self.spec = spec
        self.axes = tuple(axes)
        self.server: subprocess.Popen | None = None
        self.url: str | None = None
        self.rec = rr.RecordingStream(app_id, recording_id=recording_id, send_properties=True)
        bp = blueprint(self.axes)
        if spec.mode == "save":
            Path(spec.arg).parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(spec.arg, default_blueprint=bp)
        elif spec.mode == "spawn":
            self.rec.spawn(default_blueprint=bp)
        elif spec.mode == "connect":
            self.url = spec.arg or DEFAULT_CONNECT
            self.rec.connect_grpc(self.url, default_blueprint=bp)
        elif spec.mode == "serve":
            host = spec.arg or "127.0.0.1"
            self.server = start_server(host)
            self.url = f"rerun+http://{host}:{GRPC_PORT}/proxy"
            self.rec.connect_grpc(self.url, default_blueprint=bp)
        else:
            raise SpecError("off has no sink")
        self.rec.send_blueprint(bp)
        for node in self.axes:
            for path, (name, rgb, width) in STYLE.items():
                self.rec.log(prefix(self.axes, node) + path, rr.SeriesLines(colors=[rgb], widths=[width], names=[name]),
                             static=True)

    def send(self, cols: dict[str, np.ndarray], truth: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
             node: int | None = None) -> None:
        """``cols``: ring fields as arrays of one length (``t`` and ``wall`` included) of one
        axis, ``node`` (default: the first); ``truth``: (t, wall, w_true) of the samples that
        have a true speed."""
        rr = self.rr
        pre = prefix(self.axes, self.axes[0] if node is None else node)
        n = len(cols["t"])
        if n:
            idx = [rr.TimeColumn("sample_time", duration=cols["t"]), rr.TimeColumn("wall_time", timestamp=cols["wall"])]
            for path, field in SCALARS.items():
                if field not in cols:  # e.g. no loop timing in the lockstep simulator
                    continue
                self.rec.send_columns(
                    pre + path, indexes=idx,
                    columns=rr.Scalars.columns(scalars=np.asarray(cols[field], dtype=np.float64)),
                )
        if truth is not None and len(truth[0]):
            t, wall, w = truth
            idx = [rr.TimeColumn("sample_time", duration=t), rr.TimeColumn("wall_time", timestamp=wall)]
            self.rec.send_columns(
                pre + TRUE_SPEED, indexes=idx, columns=rr.Scalars.columns(scalars=np.asarray(w, dtype=np.float64))
            )

    def event(self, t: float, wall: float, text: str, level: str = "WARN", node: int | None = None) -> None:
        rr = self.rr
        pre = prefix(self.axes, self.axes[0] if node is None else node)
        idx = [rr.TimeColumn("sample_time", duration=[t]), rr.TimeColumn("wall_time", timestamp=[wall])]
        self.rec.send_columns(pre + EVENTS, indexes=idx, columns=rr.TextLog.columns(text=[text], level=[level]))

    def alive(self) -> bool:
        """Is there anybody to receive? (a file always; a server: its process or port)."""
        if self.spec.mode == "save":
            return True
        if self.server is not None:
            return self.server.poll() is None
        host, port = _host_port(self.url or DEFAULT_CONNECT)
        return _port_open(host, port)

    def flush(self, timeout: float = 2.0) -> bool:
        """Wait up to ``timeout`` s for what was sent to be written; False if it was not.

        The SDK raises on a timeout (rerun-sdk 0.41: "Flush timed out"), but nothing is
        lost: the data stays queued in its batcher. Under load (a starved SCHED_IDLE
        process) that is normal, and must not end the telemetry process."""
        try:
            self.rec.flush(timeout_sec=timeout)
            return True
        except RuntimeError:
            return False

    def close(self) -> None:
        try:
            # a file is the recording the user keeps: give it time; a viewer that does not
            # take its data within 5 s is hung, and shutdown must not wait on it
            wait = 30.0 if self.spec.mode == "save" else 5.0
            if not self.flush(wait):
                log.warning("telemetry: the last samples were not all written within %.0f s", wait)
            self.rec.disconnect()
        finally:
            if self.server is not None:
                stop_server(self.server)
                self.server = None


def rerun_executable() -> str:
    """The ``rerun`` CLI installed with the SDK (next to this interpreter)."""
    here = Path(sys.executable).with_name("rerun")
    return str(here) if here.exists() else (shutil.which("rerun") or "rerun")


def start_server(host: str) -> subprocess.Popen:
    """``rerun --serve-web`` bound to ``host``: gRPC on 9876, the web viewer on 9090."""
    for port in (GRPC_PORT, WEB_PORT):
        if _port_open(host, port):  # else we would stream into somebody else's server
            raise RuntimeError(f"{host}:{port} is already in use (another Rerun server? use --rerun connect)")
    p = subprocess.Popen([rerun_executable(), "--serve-web", "--bind", host, "--port", str(GRPC_PORT),
                          "--web-viewer-port", str(WEB_PORT), "--hide-welcome-screen"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    _wait_port(host, GRPC_PORT, 15.0, p)
    return p


def stop_server(p: subprocess.Popen) -> None:
    """The rerun script starts the viewer as a child: stop its whole process group."""
    import os
    import signal

    try:
        os.killpg(p.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    try:
        p.wait(5)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(5)


def _host_port(url: str) -> tuple[str, int]:
    from urllib.parse import urlsplit

    u = urlsplit(url.replace("rerun+http", "http", 1).replace("rerun+https", "https", 1))
    return u.hostname or "127.0.0.1", u.port or GRPC_PORT


def _port_open(host: str, port: int) -> bool:
    import socket

    try:
        with socket.create_connection((host, port), timeout=0.2):
            return True
    except OSError:
        return False


def _wait_port(host: str, port: int, timeout: float, p: subprocess.Popen) -> None:
    import socket

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if p.poll() is not None:
            raise RuntimeError(f"rerun server exited with {p.returncode}")
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.1)
    raise RuntimeError(f"rerun server not listening on {host}:{port} after {timeout} s")


def record_simulation(res, spec: Spec, nodes: tuple[int, ...] = (1,)) -> None:
    """The lockstep simulator's signals (``smofc sim --rerun``): the same entities as the
    daemon's stream, sample time = k * period; wall time = now + sample time. ``res``: one
    run, or a run per axis of ``nodes`` (a multi-axis scenario)."""
    runs = list(res) if isinstance(res, (list, tuple)) else [res]
    sink = RerunSink(spec, app_id="smofc-sim", axes=nodes)
    now = time.time()
    try:
        for node, r in zip(nodes, runs):
            sig = r.signals
            t = np.asarray(sig["t"], dtype=np.float64)
            wall = now + t
            cols = {name: np.asarray(v, dtype=np.float64) for name, v in sig.items() if name != "w_true"}
            cols["wall"] = wall
            cols["state"] = np.full(len(t), 2.0)  # RUNNING throughout
            sink.send(cols, (t, wall, np.asarray(sig["w_true"], dtype=np.float64)), node)
            for e in r.events:
                sink.event(e.t, now + e.t, f"{e.kind} at t = {e.t:.3f} s (tick {e.tick}): residual "
                           f"{e.residual_rpm:.2f} rpm, threshold {e.threshold_rpm:.2f} rpm; {e.reason}",
                           "WARN" if e.kind == "detection" else "INFO", node)
    finally:
        sink.close()

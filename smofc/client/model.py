"""What the client returns: frozen, typed records of the bus's state.

Speeds are in rpm, currents in A, voltages in V, times in s. A field is None when the
frame that carries it has not been heard. Coded values (state, mode, reason, fault) are
their names in the DBC's value tables (``smofc_protocol/imdu_template.dbc``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping


@dataclass(frozen=True)
class NodeInfo:
    """A node heard on the bus, from its heartbeat."""

    node: int  #: node ID, 1..31
    role: str  #: "drive" (DRIVE_HEARTBEAT) or "controller" (CTRL_HEARTBEAT)
    state: str  #: the heartbeat's state (drive: DISABLED, ENABLED, ...; controller: INIT, RUNNING, ...)
    protocol: int  #: the protocol version it speaks (the DBC's VERSION)
    uptime_s: float | None  #: the drive's uptime, s (None for a controller)
    age_s: float  #: since its last heartbeat was heard, s


@dataclass(frozen=True)
class Counters:
    """The counters an axis reports (heartbeats and diagnostics, 10 Hz); wrap at their width."""

    overruns: int | None = None  #: CTRL_HEARTBEAT: ticks that ended past their period
    missed_samples: int | None = None  #: CTRL_HEARTBEAT: ticks without the drive's samples
    missed_cycles: int | None = None  #: CTRL_TIMING: periods the loop skipped
    watchdog_trips: int | None = None  #: DRIVE_HEARTBEAT
    ctrl_bad_frames: int | None = None  #: CTRL_DIAG: bad length + bad value
    ctrl_refused: int | None = None  #: CTRL_DIAG: remote commands and references refused
    drive_bad_frames: int | None = None  #: DRIVE_DIAG: bad length + bad value + unknown kind
    drive_refused_inject: int | None = None  #: DRIVE_DIAG: injections refused
    drive_stale_cmd: int | None = None  #: DRIVE_DIAG2: commands not of their cycle
    drive_duplicate_cmd: int | None = None  #: DRIVE_DIAG2: a second command in one cycle


@dataclass(frozen=True)
class AxisStatus:
    """One axis as the bus shows it: its controller and its drive."""

    node: int
    state: str | None  #: controller state (INIT, WAIT_DRIVE, RUNNING, SAFE_STOP)
    mode: str | None  #: feedback in use (SENSOR, ESTIMATED, SAFE_STOP)
    reason: str | None  #: why it stopped ("none" while it runs)
    latched: bool  #: a stop that waits for ``clear``
    w_ref_rpm: float | None  #: speed reference
    w_meas_rpm: float | None  #: measured speed (the drive's encoder)
    w_hat_rpm: float | None  #: the observer's estimate
    residual_rpm: float | None  #: |w_meas - w_hat|, what the detector judges
    threshold_rpm: float | None  #: the detector's threshold
    current_a: float | None  #: measured current (the drive's ADC)
    i_ref_a: float | None  #: the speed loop's current reference
    voltage_v: float | None  #: the voltage commanded
    drive_state: str | None  #: DISABLED, ENABLED, WATCHDOG, ESTOP, FAULT
    drive_fault: str | None  #: the injected fault active in the drive ("none")
    counters: Counters = field(default_factory=Counters)
    #: every frame of this node heard last, by message name, its signals as decoded
    #: (coded values as numbers); what ``smofc status --json`` prints
    frames: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)


@dataclass(frozen=True)
class Sample:
    """One tick of one axis, from its CTRL_STATUS and CTRL_SIGNALS."""

    node: int
    counter: int  #: the tick's SYNC counter (16 bits, wraps)
    t: float  #: the CTRL_STATUS's bus time (CLOCK_REALTIME), s
    mode: str  #: SENSOR, ESTIMATED, SAFE_STOP
    w_hat_rpm: float
    residual_rpm: float
    threshold_rpm: float
    #: None on a tick without the drive's samples (the controller then repeats its
    #: last estimate and sends no CTRL_SIGNALS)
    w_ref_rpm: float | None
    i_ref_a: float | None
    voltage_v: float | None
    rls_r_ohm: float | None  #: the online resistance estimate (None: not identified)


@dataclass(frozen=True)
class Losses:
    """What a :meth:`signals` stream missed, so far."""

    received: int  #: samples handed out or waiting
    gaps: int  #: counters absent from each axis's sequence: lost on the way, or ticks the loop itself skipped
    overflow: int  #: dropped because the consumer fell ``maxlen`` samples behind
    restarts: int  #: sequences begun again (a controller restarted: its counter jumped)

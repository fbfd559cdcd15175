"""Supervision: the controller's states, the causes of a stop and one table of transitions.

Pure: each tick's observation (samples in, bus up) and the drive's heartbeats come in with
their times (CLOCK_MONOTONIC ns), transitions come out. The node (``node.py``) is the glue:
it feeds the supervisor, and starts the control core when the supervisor enters RUNNING.

The wire (CTRL_HEARTBEAT) knows INIT, WAIT_DRIVE, RUNNING and SAFE_STOP with a ``latched``
bit. Inside, SAFE_STOP is three states, which is what makes the rules a table:

- ``RECOVERING``: the cause was transient and ``loop.auto_recover`` is on; RUNNING again by
  itself after ``start_ticks`` good ticks (the recovery is remembered for
  ``loop.recover_holdoff_s``);
- ``LATCHED``: waits for an operator CLEAR (the wire's ``latched``);
- ``CLEARED``: an operator CLEAR removed it; RUNNING after ``start_ticks`` good ticks.

A stop enters RECOVERING or LATCHED as its cause says (``CAUSES``, ``latch_cause``). Each tick
the rules of ``RULES`` are judged in their order, at most one per group; events (ESTOP, a
non-finite output, CLEAR, shutdown) are rules too, fired when they happen.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Callable

from smofc_daemon.daemon.config import LoopConfig
from smofc_protocol.protocol import choice_names, enum_codes

log = logging.getLogger("smofc.daemon")

# the wire's enums: codes from the DBC's value tables, named here
STATE_NAMES = choice_names("CTRL_HEARTBEAT", "state")
INIT, WAIT_DRIVE, RUNNING, SAFE_STOP = enum_codes("CTRL_HEARTBEAT", "state", "INIT", "WAIT_DRIVE", "RUNNING",
                                                  "SAFE_STOP")
REASONS = choice_names("CTRL_HEARTBEAT", "reason")
(R_NONE, R_HB_LOST, R_MISSING, R_NONFINITE, R_ESTOP, R_DRIVE_LATCHED, R_SHUTDOWN, R_IMPLAUSIBLE, R_BUS_LOST,
 R_AXIS_STOPPED, R_DUPLICATE) = enum_codes(
    "CTRL_HEARTBEAT", "reason", "none", "drive_heartbeat_lost", "samples_missing", "non_finite", "estop",
    "drive_latched", "shutdown", "implausible_samples", "bus_lost", "axis_stopped", "duplicate_node")
DRIVE_OK_STATES = enum_codes("DRIVE_HEARTBEAT", "state", "DISABLED", "ENABLED")  # WATCHDOG, ESTOP, FAULT latch
DRIVE_WATCHDOG, = enum_codes("DRIVE_HEARTBEAT", "state", "WATCHDOG")  #: acknowledged by our enable = 0 commands
#: state transitions kept for --stats-json
MAX_TRANSITIONS = 1000
#: a drive heartbeat's uptime may differ from our clock's advance by this much, s
UPTIME_SLACK_S = 0.5

# the supervisor's own states; the wire's state of each in WIRE_STATE
RECOVERING, LATCHED, CLEARED = "RECOVERING", "LATCHED", "CLEARED"
WIRE_STATE = {"INIT": INIT, "WAIT_DRIVE": WAIT_DRIVE, "RUNNING": RUNNING,
              RECOVERING: SAFE_STOP, LATCHED: SAFE_STOP, CLEARED: SAFE_STOP}
STOPPED = (RECOVERING, LATCHED, CLEARED)
ALL_STATES = tuple(WIRE_STATE)
#: a stop's target: RECOVERING or LATCHED, as the cause's latch rule says
STOP = "SAFE_STOP"


@dataclass(frozen=True)
class Cause:
    """Why the loop stopped (CTRL_HEARTBEAT ``reason``)."""

    reason: int
    #: only an operator removes it: it latches whatever ``auto_recover`` says
    operator: bool
    doc: str
    #: when a transient cause is not (``latch_cause``), said in the generated table
    unless: str = ""


CAUSES = {c.reason: c for c in (
    Cause(R_MISSING, False, "`missing_limit` consecutive ticks without both samples (the last command held meanwhile)"),
    Cause(R_HB_LOST, False, "no DRIVE_HEARTBEAT for `drive_heartbeat_timeout_s`"),
    Cause(R_BUS_LOST, False, "the shell reports the bus lost (bus-off, link down); judged first, it explains the "
                             "missing samples that follow"),
    Cause(R_DRIVE_LATCHED, False, "the drive reports WATCHDOG, ESTOP or FAULT (not fought)",
          "the drive is in ESTOP or FAULT (only its WATCHDOG, our own stall, is acknowledged by our enable = 0 "
          "commands): `smofc clear --target all`"),
    Cause(R_IMPLAUSIBLE, True, "a run of `missing_limit` in which a tick's samples were beyond `max_speed_rpm` / "
                               "`max_current_a` (a broken frame source)"),
    Cause(R_NONFINITE, True, "the core's output is not finite"),
    Cause(R_DUPLICATE, True, "two answers of one kind to their SYNC from this axis's node ID, 3 ticks in a row "
                             "(`node.DUPLICATE_TICKS`): two drives configured as one node"),
    Cause(R_AXIS_STOPPED, False, "another axis stopped for a cause of its own, and `loop.stop_together` is on; "
                                 "it lasts while that axis is stopped (no hold-off latch: that axis's own stop "
                                 "latches by its rule)"),
    Cause(R_ESTOP, True, "a CTRL_COMMAND ESTOP (any target)"),
    Cause(R_SHUTDOWN, True, "SIGTERM / SIGINT: the last frames are 0 V"),
)}


@dataclass(frozen=True)
class Rule:
    """One transition: in one of ``sources``, when ``on`` holds, to ``target``."""

    group: str  #: "stop", "clear", "start" are judged each tick in that order; "event" when it happens
    on: str  #: the guard (Supervisor._on_<on>) or the event's name
    sources: tuple[str, ...]
    target: str  #: a state, or STOP (RECOVERING or LATCHED, as the cause says)
    reason: int  #: the cause a stop reports (R_NONE: not a stop)
    doc: str


RULES: tuple[Rule, ...] = (
    Rule("stop", "bus_lost", ("RUNNING",), STOP, R_BUS_LOST, "the bus is lost"),
    Rule("stop", "samples_missing", ("RUNNING",), STOP, R_MISSING,
         "`missing_limit` ticks in a row without both samples (implausible_samples if any tick of the run "
         "refused implausible ones)"),
    Rule("stop", "heartbeat_lost", ("RUNNING",), STOP, R_HB_LOST, "the drive's heartbeat is older than "
                                                                   "`drive_heartbeat_timeout_s`"),
    Rule("stop", "drive_latched", ("RUNNING",), STOP, R_DRIVE_LATCHED, "the drive reports WATCHDOG, ESTOP or FAULT"),
    Rule("stop", "drive_latched_itself", STOPPED, LATCHED, R_DRIVE_LATCHED,
         "the drive latched itself (ESTOP, FAULT) while we were stopped: that needs an operator whatever stopped us"),
    Rule("clear", "clear", STOPPED, CLEARED, R_NONE,
         "an operator CLEAR with the cause gone (samples within `missing_limit` ticks, a live heartbeat, the bus up; "
         "a drive latched in ESTOP/FAULT only with target ALL); else refused, not kept"),
    Rule("start", "init", ("INIT",), "WAIT_DRIVE", R_NONE, "the first tick"),
    Rule("start", "drive_ready", ("WAIT_DRIVE",), "RUNNING", R_NONE,
         "more than `start_ticks` good ticks (both samples, a live heartbeat, the bus up), the drive "
         "DISABLED or ENABLED, and no other axis stopped by its own cause"),
    Rule("start", "recovered", (RECOVERING,), "RUNNING", R_NONE,
         "as drive_ready, counted from the stop, the drive also in WATCHDOG, and no other axis stopped by its own "
         "cause (`stop_together`): an automatic recovery, remembered for `recover_holdoff_s`"),
    Rule("start", "cleared", (CLEARED,), "RUNNING", R_NONE,
         "as recovered, counted from the CLEAR for an operator's cause"),
    Rule("event", "estop", ALL_STATES, STOP, R_ESTOP, "CTRL_COMMAND ESTOP"),
    Rule("event", "non_finite", ("RUNNING",), STOP, R_NONFINITE, "the core's output is not finite"),
    Rule("event", "duplicate_node", ALL_STATES, STOP, R_DUPLICATE,
         "a second answer of one kind to its SYNC on this axis's node ID, 3 ticks in a row"),
    Rule("event", "axis_stopped", ("RUNNING",), STOP, R_AXIS_STOPPED,
         "another axis entered SAFE_STOP for a cause of its own (`loop.stop_together`): in the same tick"),
)
EVENTS = {r.on: r for r in RULES if r.group == "event"}
CLEAR_RULE, = (r for r in RULES if r.group == "clear")


class Supervisor:
    """The state machine of the module docstring. ``on_transition(old, new, reason)`` (wire
    codes) is called on each change of the wire's state or reason; ``on_start(restart)``
    just before RUNNING is entered (the node starts its core there)."""

    def __init__(self, loop_cfg: LoopConfig, on_transition: Callable[[int, int, int], None],
                 on_start: Callable[[bool], None], logger: logging.Logger | logging.LoggerAdapter[Any] | None = None):
        self.cfg = loop_cfg
        # what a tick reads, its own fields (compiled, a dataclass's field is a Python lookup)
        self._hb_timeout_s: float = loop_cfg.drive_heartbeat_timeout_s
        self._missing_limit: int = loop_cfg.missing_limit
        self._start_ticks: int = loop_cfg.start_ticks
        self.log = logger or log  #: where its lines go (a node's names its axis)
        self._on_transition = on_transition
        self._on_start = on_start
        self.phase = "INIT"
        self.reason = R_NONE
        # the drive, from its heartbeats
        self.drive_state: int | None = None
        self.drive_hb_ns: int | None = None
        self._drive_uptime: float | None = None
        #: a refused heartbeat (uptime, when): the start of another sequence
        self._hb_pending: tuple[float, int] | None = None
        self.reanchored = 0  #: heartbeat sequences taken over from a stale one
        #: when a CLEAR to all was accepted: the drive's state is stale until a heartbeat
        #: newer than this (ns), since the same CLEAR released the drive's own latch
        self._drive_cleared_ns: int | None = None
        self.good_in_row = 0  #: good ticks in a row (samples and a live heartbeat), this one included
        self.missing_in_row = 0
        self.implausible_in_row = 0  #: of those, ticks whose samples were refused as implausible
        self._t_auto_recovered_ns: int | None = None
        #: supervision history: transitions (k, t s since the first tick, from, to, reason)
        self.transitions: list[tuple[int, float, str, str, str]] = []
        self.safe_stops = 0
        self.fired: dict[str, int] = {}  #: how often each rule of RULES fired, by its ``on``
        self.wait_drive_max_s = 0.0
        self._wait_since_ns: int | None = None
        self._t_first_ns: int | None = None
        self._now_ns = 0
        self._k = 0
        # this tick's observation (tick())
        self._bus_lost = False
        self._peer_stopped = False
        self._hb_age: float | None = None
        #: per state, the tick rules that apply, by group, in the table's order
        self._tick_rules = {s: [[(r, getattr(self, "_on_" + r.on)) for r in RULES if r.group == g and s in r.sources]
                                for g in ("stop", "start")] for s in ALL_STATES}

    # --------------------------------------------------------------- the wire
    @property
    def state(self) -> int:
        return WIRE_STATE[self.phase]

    @property
    def latched(self) -> bool:
        return self.phase == LATCHED

    # --------------------------------------------------------------- inputs
    def drive_heartbeat(self, state: int, uptime_s: float, now_ns: int) -> bool:
        """A DRIVE_HEARTBEAT at ``now_ns``; False (not taken) if its uptime did not follow our clock.

        End-to-end check (as AUTOSAR E2E counters): CAN does not say who sent a frame; a
        forged or replayed heartbeat would otherwise latch us (state) or keep a dead drive
        alive (liveness). After a silence longer than the timeout any uptime is taken: a
        restarted drive starts again from 0."""
        if self.drive_hb_ns is not None and self._drive_uptime is not None:
            silent = (now_ns - self.drive_hb_ns) / 1e9
            if silent <= self._hb_timeout_s and \
                    abs(uptime_s - (self._drive_uptime + silent)) > UPTIME_SLACK_S:
                # Not the taken one's sequence. Two in a row that follow each other are
                # one drive's sequence, and the taken one was what was stale: a heartbeat
                # read late from a queue (the loop's start, a stall) is judged by when it
                # was read. Two drives on one ID interleave, and never re-anchor.
                p = self._hb_pending
                self._hb_pending = (uptime_s, now_ns)
                if p is None or abs(uptime_s - (p[0] + (now_ns - p[1]) / 1e9)) > UPTIME_SLACK_S:
                    return False
                self.reanchored += 1
                self.log.info("drive heartbeat: two in a row follow each other, not the one taken before: taken "
                         "(uptime %.2f s)", uptime_s)
        self._hb_pending = None
        self._drive_uptime = uptime_s
        self.drive_state = state
        self.drive_hb_ns = now_ns
        return True

    def tick(self, k: int, now_ns: int, have: bool, implausible: bool, bus_lost: bool,
             clear_target: int | None, peer_stopped: bool = False) -> str:
        """The end of tick k's window: ``have`` both samples of the tick, plausible;
        ``implausible`` they came but were refused as implausible; ``bus_lost`` the shell's
        transport cannot carry frames now; ``clear_target`` a CLEAR of this tick
        (CTRL_COMMAND target), judged between the stops and the starts. The rules of the
        table; ``peer_stopped``: another axis is stopped by a cause of its own and
        ``stop_together`` is on (this one does not start or recover meanwhile). Returns what
        the CLEAR did ("" none, "running" the node's, "accepted", or why it was refused)."""
        self._k, self._now_ns, self._bus_lost = k, now_ns, bus_lost
        self._peer_stopped = peer_stopped
        if self._t_first_ns is None:
            self._t_first_ns = now_ns
        hb = self.drive_hb_ns
        self._hb_age = None if hb is None else (now_ns - hb) / 1e9
        if have:
            self.missing_in_row = self.implausible_in_row = 0
        else:
            self.missing_in_row += 1
            self.implausible_in_row += implausible
        age = self._hb_age
        if have and age is not None and age <= self._hb_timeout_s and not bus_lost:
            self.good_in_row += 1
        else:
            self.good_in_row = 0
        stops, starts = self._tick_rules[self.phase]
        for rule, guard in stops:
            if guard():
                self._fire(rule, self._stop_reason(rule))
                break
        cleared = self._clear(clear_target) if clear_target is not None else ""
        while starts:  # INIT -> WAIT_DRIVE -> RUNNING may take one tick
            for rule, guard in starts:
                if guard():
                    self._fire(rule, R_NONE)
                    starts = self._tick_rules[self.phase][1]
                    break
            else:
                break
        return cleared

    def event(self, name: str, k: int, now_ns: int) -> bool:
        """An event rule (ESTOP, non_finite) in tick k at ``now_ns``; False if it does not apply here."""
        rule = EVENTS[name]
        if self.phase not in rule.sources:
            return False
        self._k, self._now_ns = k, now_ns
        self._fire(rule, rule.reason)
        return True

    def shutdown(self) -> None:
        """The daemon stops: SAFE_STOP (shutdown) on the wire, no transition logged (the
        shell is leaving)."""
        if self.phase not in STOPPED or self.reason == R_NONE:
            self.reason = R_SHUTDOWN
        if self.phase not in STOPPED:
            self.phase = LATCHED

    # --------------------------------------------------------------- guards
    def _hb_live(self) -> bool:
        age = self._hb_age
        return age is not None and age <= self._hb_timeout_s

    def _on_bus_lost(self) -> bool:
        return self._bus_lost

    def _on_samples_missing(self) -> bool:
        return self.missing_in_row >= self._missing_limit

    def _on_heartbeat_lost(self) -> bool:
        age = self._hb_age
        return age is not None and age > self._hb_timeout_s

    def _on_drive_latched(self) -> bool:
        return self.drive_state is not None and self.drive_state not in DRIVE_OK_STATES

    def _on_drive_latched_itself(self) -> bool:
        return (self._on_drive_latched() and self.drive_state != DRIVE_WATCHDOG
                and not (self.reason == R_DRIVE_LATCHED and self.phase == LATCHED) and not self._drive_state_stale())

    def _ready(self) -> bool:
        return self.good_in_row > self._start_ticks

    def _on_init(self) -> bool:
        return True

    def _on_drive_ready(self) -> bool:
        return self._ready() and self.drive_state in DRIVE_OK_STATES and not self._peer_stopped

    def _on_recovered(self) -> bool:
        # WATCHDOG is acknowledged by our enable = 0 commands (the drive is off)
        return self._ready() and (self.drive_state in DRIVE_OK_STATES or self.drive_state == DRIVE_WATCHDOG) \
            and not self._peer_stopped

    def _on_cleared(self) -> bool:
        return self._on_recovered()

    def _drive_state_stale(self) -> bool:
        """A CLEAR to all released the drive's latch too, and no drive heartbeat came since:
        its last state (latched) is not the drive's state now. Judged again at the next."""
        t = self._drive_cleared_ns
        if t is None:
            return False
        if self.drive_hb_ns is not None and self.drive_hb_ns > t:
            self._drive_cleared_ns = None
            return False
        return True

    def _stop_reason(self, rule: Rule) -> int:
        if rule.reason == R_MISSING and self.implausible_in_row:
            # The reason names the run of bad ticks, not its last tick: on a loaded host
            # some ticks of a run of implausible samples are merely late, and
            # "samples_missing" would hide the broken frame source.
            return R_IMPLAUSIBLE
        return rule.reason

    # --------------------------------------------------------------- the clear
    def _clear(self, target: int) -> str:
        """An operator CLEAR (target 0 ALL or 1 CTRL): accepted if the cause is gone."""
        if self.phase == "RUNNING":
            return "running"  # the node's: the detector's latch on the estimate
        if self.phase not in CLEAR_RULE.sources:
            return ""
        present = ""
        if not (self.missing_in_row < self._missing_limit and self._hb_live() and not self._bus_lost):
            # judged as the supervision judges a running loop: samples within
            # missing_limit ticks, not on this very tick (on a loaded host the tick a
            # CLEAR lands on can miss its window while the samples flow)
            present = f"no samples in the last {self._missing_limit} ticks with a live drive heartbeat"
        elif self.drive_state not in DRIVE_OK_STATES + (DRIVE_WATCHDOG,) and target != 0:
            present = f"the drive is latched (state {self.drive_state}): clear it too (--target all)"
        if present:
            return f"cause still present ({REASONS[self.reason]}: {present})"
        if CAUSES[self.reason].operator:
            # the cause was removed only now: the good ticks count from here
            self.good_in_row = 0
        if target == 0:
            self._drive_cleared_ns = self._now_ns
        self.fired[CLEAR_RULE.on] = self.fired.get(CLEAR_RULE.on, 0) + 1
        self._go(CLEARED, self.reason)
        self.log.info("clear accepted (%s): RUNNING after %d good samples", REASONS[self.reason], self._start_ticks)
        return "accepted"

    # --------------------------------------------------------------- moves
    def latch_cause(self, reason: int) -> str:
        """Why a stop for ``reason`` must wait for an operator CLEAR ("" if it need not)."""
        if CAUSES[reason].operator:
            return f"{REASONS[reason]} is an operator's cause"
        if reason == R_DRIVE_LATCHED and self.drive_state != DRIVE_WATCHDOG:
            return f"the drive is latched in state {self.drive_state} (its own CLEAR)"
        if not self.cfg.auto_recover:
            return "auto_recover off"
        if reason == R_AXIS_STOPPED:
            return ""  # it follows the other axis: that one's own stop is what latches
        t = self._t_auto_recovered_ns
        holdoff = self.cfg.recover_holdoff_s
        if t is not None and (self._now_ns - t) / 1e9 < holdoff:
            return (f"a second stop {(self._now_ns - t) / 1e9:.2f} s after an automatic recovery "
                    f"(loop.recover_holdoff_s {holdoff:g} s)")
        return ""

    def _fire(self, rule: Rule, reason: int) -> None:
        self.fired[rule.on] = self.fired.get(rule.on, 0) + 1
        if rule.target == "RUNNING":
            automatic = self.phase == RECOVERING
            restart = self.phase in STOPPED
            old_reason = self.reason
            self._on_start(restart)
            self._go("RUNNING", R_NONE)
            if restart:
                if automatic:
                    self._t_auto_recovered_ns = self._now_ns
                self.log.info("%s: RUNNING again after SAFE_STOP (%s)",
                              "recovered by itself" if automatic else "cleared", REASONS[old_reason])
        elif rule.target in (STOP, LATCHED):
            self._stop(reason)
        else:
            self._go(rule.target, reason)

    def _stop(self, reason: int) -> None:
        """SAFE_STOP for ``reason``: LATCHED or RECOVERING as its cause says. Already stopped
        for it: it happened again (its latch and the count of good ticks start again)."""
        # the good ticks that may end it are counted from here (the sample of this tick
        # came before the stop)
        self.good_in_row = 0
        if self.phase not in STOPPED:
            self.safe_stops += 1
        why = self.latch_cause(reason)
        if self.phase == LATCHED:
            target = LATCHED  # a stop does not release a latch
        elif why:
            target = LATCHED
            if why != "auto_recover off":
                self.log.warning("SAFE_STOP (%s) holds until an operator CLEAR: %s", REASONS[reason], why)
        else:
            target = RECOVERING
        self._go(target, reason)

    def _go(self, phase: str, reason: int) -> None:
        old_state, state = self.state, WIRE_STATE[phase]
        self.phase = phase
        if (state, reason) == (old_state, self.reason):
            return
        now = self._now_ns
        if old_state == WAIT_DRIVE and self._wait_since_ns is not None:
            self.wait_drive_max_s = max(self.wait_drive_max_s, (now - self._wait_since_ns) / 1e9)
            self._wait_since_ns = None
        if state == WAIT_DRIVE:
            self._wait_since_ns = now
        if len(self.transitions) < MAX_TRANSITIONS:
            t = (now - self._t_first_ns) / 1e9 if self._t_first_ns is not None else 0.0
            self.transitions.append((self._k, round(t, 4), STATE_NAMES[old_state], STATE_NAMES[state],
                                     REASONS[reason]))
        self.reason = reason
        self._on_transition(old_state, state, reason)

    def wait_drive_s(self) -> float:
        """The longest wait in WAIT_DRIVE so far (the current one included), s."""
        wait = self.wait_drive_max_s
        if self.state == WAIT_DRIVE and self._wait_since_ns is not None:
            wait = max(wait, (self._now_ns - self._wait_since_ns) / 1e9)
        return wait

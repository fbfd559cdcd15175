"""Fault detection and feedback switching (paper Sec. III-B, and the robust variant).

Residual e = w_meas - w_hat (rpm). The detectors evaluate r = |e_f|, e_f the residual
low-passed with ``residual_filter_s`` (0: r = |e|, the paper): the residual's noise is
near white at the sample rate, a sensor fault worth detecting slowly is not. Threshold:
absolute (the paper's 8 rpm = 8 % of 100 rpm), relative to |w_ref| with a floor, or
adaptive (the base widened by the bound of the model-uncertainty part of the residual:
the current's transient, the gap between the model in use and the identified one, the
observer off its sliding set). Detectors:

* ``threshold`` (the paper): alarm while r > threshold.
* ``cusum``: a one-sided CUSUM g = max(0, g + (r - nu) h), alarm while g > H. A slowly
  growing fault (incipient) raises g long before r reaches a fixed threshold that must
  sit above every fault-free transient; nu and H set the false-alarm rate.

A residual of ``instant_factor`` base thresholds alarms at once on the raw residual (a
disconnect within a sample, not delayed by the filter); with ``fast_drift_rpm`` a second
CUSUM on the raw residual catches what is faster than the filter and below that (a
burst).

Policies: ``paper`` follows the alarm sample by sample (which reproduces the paper's
back-and-forth switching at a 4 rpm threshold, Fig. 9c); ``robust`` debounces the
alarm, re-admits the sensor only after the residual stayed below ``hysteresis`` x
threshold for ``readmit_s``, and can latch until an operator clear.

Each is a registered part with the keys of ``FdiConfig`` it reads (``KEYS``): threshold
models in ``THRESHOLD_MODELS`` (``threshold_mode``), detectors in ``DETECTORS``
(``detector``), policies in ``POLICIES`` (``policy``); ``FaultDetector`` composes one of
each with the keys they share (``SHARED_KEYS``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Final

from smofc_daemon.core.config import FdiConfig
from smofc_protocol.protocol import choice_names, enum_codes

#: the feedback modes, by their codes on the wire (CTRL_STATUS.mode and CTRL_HEARTBEAT.mode)
MODE_NAMES = choice_names("CTRL_STATUS", "mode")
_MODE_CODES = enum_codes("CTRL_STATUS", "mode", "SENSOR", "ESTIMATED", "SAFE_STOP")
# Final: constants in C where the core is compiled, not a dictionary lookup per use
SENSOR: Final = _MODE_CODES[0]
ESTIMATED: Final = _MODE_CODES[1]
SAFE_STOP: Final = _MODE_CODES[2]
if choice_names("CTRL_HEARTBEAT", "mode") != MODE_NAMES:
    raise RuntimeError("the DBC's CTRL_STATUS.mode and CTRL_HEARTBEAT.mode value tables disagree")


@dataclass(frozen=True)
class FdiEvent:
    tick: int
    t: float  #: s
    kind: str  #: "detection", "readmission" or "clear"
    residual_rpm: float
    threshold_rpm: float
    reason: str


#: keys every part may read: the base threshold (the widening is measured from it), the
#: residual's low-pass and the instant alarm
SHARED_KEYS = ("threshold_rpm", "residual_filter_s", "instant_factor")


# ------------------------------------------------------------ threshold models
class ThresholdModel:
    """The threshold in force (rpm) from the operating point; ``base`` is it without the
    observer-error widening, the instant alarm's reference (a step of the command makes
    |i_hat - i| jump by its timing error on a real bus, and a disconnect is such a step)."""

    KEYS: ClassVar[tuple[str, ...]] = ()

    def __init__(self, cfg: FdiConfig):
        self.cfg = cfg
        self.base = cfg.threshold_rpm
        self._thr = cfg.threshold_rpm  # read once (compiled.py's docstring: fields in C, the same doubles)

    def threshold(self, fd: FaultDetector, w_ref_rpm: float, h: float, s_obs: float, i_meas: float,
                  model_gap_rpm: float, rpm_per_a: float) -> float:
        raise NotImplementedError


class AbsoluteThreshold(ThresholdModel):
    """The paper's: a fixed threshold."""

    def threshold(self, fd: FaultDetector, w_ref_rpm: float, h: float, s_obs: float, i_meas: float,
                  model_gap_rpm: float, rpm_per_a: float) -> float:
        self.base = self._thr
        return self.base


class RelativeThreshold(ThresholdModel):
    """A share of |w_ref| with a floor (low speed)."""

    KEYS: ClassVar[tuple[str, ...]] = ("threshold_percent", "threshold_floor_rpm")

    def __init__(self, cfg: FdiConfig):
        super().__init__(cfg)
        self._floor, self._percent = cfg.threshold_floor_rpm, cfg.threshold_percent  # its keys, once

    def threshold(self, fd: FaultDetector, w_ref_rpm: float, h: float, s_obs: float, i_meas: float,
                  model_gap_rpm: float, rpm_per_a: float) -> float:
        self.base = max(self._floor, self._percent / 100.0 * abs(w_ref_rpm))
        return self.base


class AdaptiveThreshold(ThresholdModel):
    """``threshold_rpm`` widened by the bound of the model-uncertainty part of the residual."""

    KEYS: ClassVar[tuple[str, ...]] = ("speed_uncertainty_percent", "resistance_uncertainty_percent",
            "current_transient_rpm_per_a", "current_slow_s", "model_gap_gain", "s_gain_rpm_per_ma", "s_deadband_ma",
            "s_hold_s")

    def __init__(self, cfg: FdiConfig):
        super().__init__(cfg)
        self.s_env = 0.0  #: envelope of the observer's current error above its deadband, mA
        self.i_slow = 0.0  #: the current low-passed with current_slow_s, A
        self.i_fast = 0.0  #: the current low-passed with residual_filter_s, A
        # its keys read once (module docstring of compiled.py: fields in C, the same doubles)
        c = cfg
        self._deadband, self._hold, self._slow = c.s_deadband_ma, c.s_hold_s, c.current_slow_s
        self._thr0, self._speed_share = c.threshold_rpm, c.speed_uncertainty_percent / 100.0
        self._transient, self._gap_gain = c.current_transient_rpm_per_a, c.model_gap_gain
        self._r_share, self._s_gain = c.resistance_uncertainty_percent / 100.0, c.s_gain_rpm_per_ma

    def threshold(self, fd: FaultDetector, w_ref_rpm: float, h: float, s_obs: float, i_meas: float,
                  model_gap_rpm: float, rpm_per_a: float) -> float:
        # Robust residual evaluation: while the observer is thrown off (a load step,
        # an acceleration it does not model), its estimate is off by about
        # 0.5 rpm/mA of |i_hat - i|; a sensor fault leaves i_hat - i alone (the
        # observer does not see the sensor), so the widening costs no detection.
        # A peak envelope decaying with s_hold_s: the speed error outlasts s.
        over = max(0.0, abs(s_obs) * 1e3 - self._deadband)
        hold = self._hold
        self.s_env = max(over, self.s_env * (1.0 - h / hold) if h < hold else 0.0)
        self.i_slow += min(h / self._slow, 1.0) * (i_meas - self.i_slow)
        # the bound is evaluated on the residual's time scale: the current low-passed
        # as the residual is (its measurement noise would otherwise widen it always)
        self.i_fast = fd.lowpass(self.i_fast, i_meas, h)
        self.base = (self._thr0 + self._speed_share * abs(w_ref_rpm)
                     + self._transient * abs(self.i_fast - self.i_slow)
                     + self._gap_gain * model_gap_rpm
                     + self._r_share * rpm_per_a * abs(self.i_fast))
        return self.base + self._s_gain * self.s_env


THRESHOLD_MODELS: dict[str, type[ThresholdModel]] = {
    "absolute": AbsoluteThreshold, "relative": RelativeThreshold, "adaptive": AdaptiveThreshold}


# ------------------------------------------------------------------- detectors
class Detector:
    """The alarm from the low-passed residual ``r`` and the raw one ``r_raw`` (rpm)."""

    KEYS: ClassVar[tuple[str, ...]] = ()

    def __init__(self, cfg: FdiConfig):
        self.cfg = cfg
        #: the residual |e_f| below which the sensor is re-admitted (or an operator clear
        #: accepted), rpm: the last sample's
        self.readmit_level = float("inf")
        #: evidence of a fault, however weak: the online identification must not learn it
        self.evidence = False

    def alarm(self, fd: FaultDetector, r: float, r_raw: float, thr: float, h: float) -> bool:
        raise NotImplementedError

    def reset(self) -> None:
        """Forget the evidence (a re-admission, an operator clear, the commissioning window)."""

    def why(self, r: float, thr: float) -> str:
        raise NotImplementedError

    def readmitted(self) -> str:
        raise NotImplementedError


class ThresholdDetector(Detector):
    """The paper's: alarm while r > threshold."""

    KEYS: ClassVar[tuple[str, ...]] = ("hysteresis",)

    def alarm(self, fd: FaultDetector, r: float, r_raw: float, thr: float, h: float) -> bool:
        self.readmit_level = self.cfg.hysteresis * thr
        return r > thr

    def why(self, r: float, thr: float) -> str:
        return f"residual {r:.2f} rpm > threshold {thr:.2f} rpm"

    def readmitted(self) -> str:
        return f"residual < {self.cfg.hysteresis:g} x threshold"


class CusumDetector(Detector):
    """A one-sided CUSUM on the low-passed residual, and (``fast_drift_rpm``) one on the raw."""

    KEYS: ClassVar[tuple[str, ...]] = ("cusum_drift_rpm", "cusum_h_rpm_s", "fast_drift_rpm", "fast_h_rpm_s")

    def __init__(self, cfg: FdiConfig):
        super().__init__(cfg)
        self.g = 0.0  #: CUSUM sum, rpm s
        self.g_fast = 0.0  #: the raw residual's CUSUM sum (fast_drift_rpm), rpm s
        # its keys read once (module docstring of compiled.py: fields in C, the same doubles)
        c = cfg
        self._drift, self._thr0, self._h, self._g_max = c.cusum_drift_rpm, c.threshold_rpm, c.cusum_h_rpm_s, \
            2.0 * c.cusum_h_rpm_s
        self._fast = c.fast_drift_rpm is not None
        self._fast_drift = c.fast_drift_rpm if c.fast_drift_rpm is not None else 0.0
        self._fast_h, self._fast_max = c.fast_h_rpm_s, 2.0 * c.fast_h_rpm_s

    def alarm(self, fd: FaultDetector, r: float, r_raw: float, thr: float, h: float) -> bool:
        # the allowance grows with the adaptive threshold's widening (0 otherwise)
        nu = self._drift + (thr - self._thr0)
        # back to the sensor only once the residual is inside the allowance again (no
        # evidence of a fault): a fraction of the threshold would re-admit a fault the
        # CUSUM caught at a few rpm, again and again while it grows. Without the
        # observer-error widening: the switch itself, and a late sample on a real bus,
        # throw |i_hat - i| up for a moment (measured: 40 rpm of widening, and a 41 rpm
        # fault re-admitted)
        self.readmit_level = self._drift + (fd.threshold_base - self._thr0)
        self.g = min(max(0.0, self.g + (r - nu) * h), self._g_max)
        # a residual of several thresholds needs no accumulating (a disconnected sensor)
        alarm = self.g > self._h or fd.instant(r_raw)
        if self._fast:
            # the raw residual's own CUSUM: what the low-pass would delay (a burst)
            nu_fast = self._fast_drift + (thr - self._thr0)
            self.g_fast = min(max(0.0, self.g_fast + (r_raw - nu_fast) * h), self._fast_max)
            alarm = alarm or self.g_fast > self._fast_h
        self.evidence = self.g > 0.0 or self.g_fast > 0.0
        return alarm

    def reset(self) -> None:
        self.g = self.g_fast = 0.0

    def why(self, r: float, thr: float) -> str:
        c = self.cfg
        if c.fast_drift_rpm is not None and self.g_fast > c.fast_h_rpm_s:
            return f"raw-residual CUSUM {self.g_fast:.3f} rpm s > {c.fast_h_rpm_s:g} (residual {r:.2f} rpm)"
        return f"CUSUM {self.g:.3f} rpm s > {c.cusum_h_rpm_s:g} (residual {r:.2f} rpm)"

    def readmitted(self) -> str:
        return "residual inside the CUSUM allowance"


DETECTORS: dict[str, type[Detector]] = {"threshold": ThresholdDetector, "cusum": CusumDetector}


# -------------------------------------------------------------------- policies
class Policy:
    """The feedback (``fd.mode``) from the alarm; returns the event it caused."""

    KEYS: ClassVar[tuple[str, ...]] = ()

    def __init__(self, cfg: FdiConfig):
        self.cfg = cfg

    def switch(self, fd: FaultDetector, alarm: bool, tick: int, t: float, r: float, thr: float,
               r_raw: float) -> FdiEvent | None:
        raise NotImplementedError

    def clear(self) -> None:
        """An operator clear: forget the timers."""


class PaperPolicy(Policy):
    """Follow the alarm sample by sample (the paper's back-and-forth, Fig. 9c)."""

    def switch(self, fd: FaultDetector, alarm: bool, tick: int, t: float, r: float, thr: float,
               r_raw: float) -> FdiEvent | None:
        if alarm and fd.mode == SENSOR:
            fd.mode = ESTIMATED
            return FdiEvent(tick, t, "detection", r, thr, fd.why(r, thr, r_raw))
        if not alarm and fd.mode == ESTIMATED:
            fd.mode = SENSOR
            return FdiEvent(tick, t, "readmission", r, thr, "alarm gone")
        return None


class RobustPolicy(Policy):
    """Debounce the alarm, re-admit after ``readmit_s`` below the re-admission level, latch."""

    KEYS: ClassVar[tuple[str, ...]] = ("debounce_s", "readmit_s", "latch")

    def __init__(self, cfg: FdiConfig):
        super().__init__(cfg)
        self._alarm_since: float | None = None
        self._low_since: float | None = None

    def switch(self, fd: FaultDetector, alarm: bool, tick: int, t: float, r: float, thr: float,
               r_raw: float) -> FdiEvent | None:
        c = self.cfg
        if fd.mode == SENSOR:
            if alarm:
                if self._alarm_since is None:
                    self._alarm_since = t
                if t - self._alarm_since >= c.debounce_s - 1e-12 or fd.instant(r_raw):
                    fd.mode = ESTIMATED
                    self._low_since = None
                    return FdiEvent(tick, t, "detection", r, thr, fd.why(r, thr, r_raw)
                                    + f" for {c.debounce_s * 1e3:.0f} ms")
            else:
                self._alarm_since = None
        elif fd.mode == ESTIMATED and not c.latch:
            if r < fd.detector.readmit_level:
                if self._low_since is None:
                    self._low_since = t
                if t - self._low_since >= c.readmit_s - 1e-12:
                    fd.mode = SENSOR
                    self._alarm_since = None
                    fd.detector.reset()
                    return FdiEvent(tick, t, "readmission", r, thr,
                                    fd.detector.readmitted() + f" for {c.readmit_s:g} s")
            else:
                self._low_since = None
        return None

    def clear(self) -> None:
        self._alarm_since = self._low_since = None


POLICIES: dict[str, type[Policy]] = {"paper": PaperPolicy, "robust": RobustPolicy}


# ------------------------------------------------------------------ composed
class FaultDetector:
    """One threshold model, one detector and one policy, as ``cfg`` names them."""

    def __init__(self, cfg: FdiConfig):
        self.cfg = cfg
        self.model = THRESHOLD_MODELS[cfg.threshold_mode](cfg)
        self.detector = DETECTORS[cfg.detector](cfg)
        self.policy = POLICIES[cfg.policy](cfg)
        self.mode = SENSOR
        self.residual_rpm = 0.0
        self.threshold_rpm = cfg.threshold_rpm
        self.e_f = 0.0  #: the signed residual w_meas - w_hat low-passed with residual_filter_s, rpm
        self.alarm = False
        self.alarm_prev = False
        self.events: list[FdiEvent] = []
        self._tau = cfg.residual_filter_s  #: s
        self._instant = cfg.instant_factor is not None
        self._instant_factor = cfg.instant_factor if cfg.instant_factor is not None else 0.0

    @property
    def threshold_base(self) -> float:
        """The threshold without the observer-error widening, rpm (the instant alarm's reference)."""
        return self.model.base

    @property
    def readmit_level(self) -> float:
        return self.detector.readmit_level

    @property
    def evidence(self) -> bool:
        """The CUSUM sum is charging (the residual left the allowance): the identification pauses."""
        return self.detector.evidence

    def lowpass(self, y: float, x: float, h: float) -> float:
        tau = self._tau
        return x if tau <= 0.0 else y + min(h / tau, 1.0) * (x - y)

    def threshold(self, w_ref_rpm: float, h: float = 0.0, s_obs: float = 0.0, i_meas: float = 0.0,
                  model_gap_rpm: float = 0.0, rpm_per_a: float = 0.0) -> float:
        """The threshold in force, rpm. ``s_obs``: the observer's current error i_hat - i
        (A) after its step, its own measure of being off the sliding set (adaptive mode).
        ``model_gap_rpm``: what the gap between the model in use and the identified one
        makes of the estimate (rpm, adaptive mode); ``rpm_per_a``: R / Kb of the model in
        use (rpm/A), what an R error of 100 % makes of the estimate per A."""
        return self.model.threshold(self, w_ref_rpm, h, s_obs, i_meas, model_gap_rpm, rpm_per_a)

    def update(self, tick: int, t: float, h: float, w_meas_rpm: float, w_hat_rpm: float, w_ref_rpm: float,
               inhibit: bool = False, s_obs: float = 0.0, i_meas: float = 0.0,
               model_gap_rpm: float = 0.0, rpm_per_a: float = 0.0) -> FdiEvent | None:
        """One sample; returns the event it caused, if any. ``self.mode`` is the feedback.
        ``inhibit``: residual and threshold are computed, no alarm is raised (the
        commissioning window of the online identification, while the sensor is trusted)."""
        e = w_meas_rpm - w_hat_rpm
        r_raw = abs(e)
        # the detectors evaluate the low-passed residual: its noise (near white, ~1 rpm
        # RMS at 500 Hz) drops by ~sqrt(h / 2 tau), a fault growing over seconds does not
        self.e_f = self.lowpass(self.e_f, e, h)
        r = abs(self.e_f)
        thr = self.model.threshold(self, w_ref_rpm, h, s_obs, i_meas, model_gap_rpm, rpm_per_a)
        self.residual_rpm, self.threshold_rpm = r_raw, thr
        det = self.detector
        if inhibit and self.mode == SENSOR:
            # commissioning: a model error is learnt, not alarmed (one of R +30 % gives
            # ~60 rpm on the start-up ramp, as much as a disconnect: the two cannot be told
            # apart by the residual, so the sensor is trusted for the window)
            det.reset()
            self.alarm = self.alarm_prev = det.evidence = False
            det.readmit_level = float("inf")
            return None
        alarm = self.alarm = det.alarm(self, r, r_raw, thr, h)
        if alarm == self.alarm_prev and self.mode == SENSOR and not alarm:
            return None  # the common case, kept cheap: healthy and quiet
        self.alarm_prev = alarm
        ev = self.policy.switch(self, alarm, tick, t, r, thr, r_raw)
        if ev is not None:
            self.events.append(ev)
        return ev

    def instant(self, r_raw: float) -> bool:
        """The raw residual past instant_factor thresholds (without the widening): an alarm
        that needs no debounce and no accumulating (a disconnected sensor)."""
        return self._instant and r_raw > self._instant_factor * self.model.base

    def why(self, r: float, thr: float, r_raw: float) -> str:
        c = self.cfg
        if self.instant(r_raw):
            # said as what it is: neither sum need have charged (a log read "CUSUM 0.000
            # rpm s > 0.12" for a disconnect)
            return (f"raw residual {r_raw:.2f} rpm > {c.instant_factor:g} x threshold {self.model.base:.2f} rpm "
                    "(instant)")
        return self.detector.why(r, thr)

    def clear_refusal(self) -> str:
        """Why an operator clear would be refused now ('' if it would not): the feedback is
        on the estimate and the residual says the sensor is still bad (an alarm, or the
        filtered residual at or above the level the automatic re-admission asks for). A
        clear that returned a bad sensor to the feedback would be detected again at once,
        after the fault it caused had driven the motor for a debounce."""
        if self.mode != ESTIMATED:
            return ""
        r = abs(self.e_f)
        level = self.detector.readmit_level
        if self.alarm or not r < level:
            return f"residual {r:.2f} rpm, the sensor is re-admitted below {level:.2f} rpm"
        return ""

    def clear(self, tick: int, t: float) -> FdiEvent:
        """Operator clear: back to the sensor (a latched detection included). The caller
        asks :meth:`clear_refusal` first."""
        self.mode = SENSOR
        self.detector.reset()
        self.policy.clear()
        ev = FdiEvent(tick, t, "clear", self.residual_rpm, self.threshold_rpm, "operator clear")
        self.events.append(ev)
        return ev

"""Configuration of the control core (shared by the daemon and the simulator).

Units: SI (rad/s, A, V, s) unless a key says rpm.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from smofc_common.config import ConfigError, deep_merge, from_dict, param, to_dict
from smofc_common.nominal import nominal
from smofc_daemon.core.presets import PRESETS
from smofc_protocol.protocol import choice_names


@dataclass
class ModelParams:
    """The controller's nominal model of the plant (eq. 1-2): what it believes, not the truth."""

    RENAMED: ClassVar[dict[str, str]] = {"command_delay": "command_delay_s", "v_max": "max_voltage_v",
                                         "i_max": "max_current_a"}

    R: float = param(nominal("R"), "ohm", gt=0)
    L: float = param(nominal("L"), "H", gt=0)
    Kt: float = param(nominal("Kt"), "N m/A", gt=0)
    Kb: float = param(nominal("Kb"), "V s/rad", gt=0)
    J: float = param(nominal("J"), "kg m^2", gt=0)
    B: float = param(nominal("B"), "N m s/rad", min=0)
    Tc: float = param(nominal("Tc"), "N m", "nominal Coulomb friction (observer feed-forward)", min=0)
    friction_eps: float = param(nominal("friction_eps"), "rad/s", "zero-speed smoothing of the friction model", gt=0)
    max_voltage_v: float = param(nominal("max_voltage_v"), "V", "amplifier rail: the voltage command saturates here",
                                 gt=0)
    command_delay_s: float = param(500e-6, "s", "sample -> command latency: the old voltage holds this long into each "
                                                "step", min=0)
    max_current_a: float = param(nominal("max_current_a"), "A", "current reference limit", gt=0)


@dataclass
class ObserverConfig:
    """The speed observer: ``kind`` picks one of core/observer.py OBSERVERS; the gains
    below are the generalised super-twisting observer's (Moreno & Osorio 2012)."""

    kind: str = param("super_twisting", choices=["super_twisting"])
    k1: float = param(8.0, "(rad/s)/A^0.5", "kappa11: gain of the |s|^1/2 term", gt=0)
    k2: float = param(80.0, "(rad/s^2)", "kappa12: gain of the integral (sign) term, above the unmodelled "
                                         "acceleration", gt=0)
    k3: float = param(0.0, "1/A^0.5", "kappa13: linear-term weight of phi1/phi2", min=0)
    acceleration_feedforward: bool = param(True, doc="feed the model acceleration (Kt i - B w - Tc)/J into the "
                                                     "integral state")
    load_adaptation: float = param(20.0, "1/s", "learning rate of the persistent unmodelled torque (0: off)",
                                   min=0, max=100)
    max_unmodelled_accel: float = param(20.0, "rad/s^2", "the bound C on |dw/dt - a_ff| the gains must dominate",
                                        gt=0)


@dataclass
class FdiConfig:
    """Residual evaluation and feedback switching (paper Sec. III-B, and ours). Which part
    reads which key: core/fdi.py (each part's KEYS)."""

    threshold_rpm: float = param(8.0, "rpm", "the base threshold (absolute; adaptive widens it)", gt=0)
    threshold_mode: str = param("adaptive", choices=["absolute", "relative", "adaptive"],
                                doc="the threshold model (core/fdi.py THRESHOLD_MODELS)")
    threshold_percent: float = param(8.0, "%", "relative: the threshold as a share of |w_ref|", gt=0, max=100)
    threshold_floor_rpm: float = param(4.0, "rpm", "relative: the lowest threshold (low speed)", gt=0)
    # what a Kb = Kt error the identification has not removed leaves in the estimate
    speed_uncertainty_percent: float = param(0.0, "%", "adaptive: threshold added per |w_ref|", min=0, max=50)
    # the R error the online identification leaves (its 10 s memory behind a drift of 0.05 %/s),
    # as this share of R |i| / Kb (i low-passed)
    resistance_uncertainty_percent: float = param(0.5, "%", "adaptive: threshold added per R |i| / Kb", min=0, max=50)
    # i_f: the current low-passed as the residual. An R error the identification has not removed
    # biases the estimate by dR i / Kb; the slow part is learnt, the transient part is bounded
    # here: 8 rpm/A = 5 % of R / Kb
    current_transient_rpm_per_a: float = param(8.0, "rpm/A", "adaptive: threshold added per A of |i_f - i_slow|",
                                               min=0)
    current_slow_s: float = param(2.0, "s", "adaptive: time constant of i_slow", gt=0)
    # the gap |(Kb - Kb_ls) w + (R - R_ls) i| / Kb between the model in use and the identifier's
    # least-squares one: the in-use model follows at rls.max_rate_per_s, so a model error the
    # commissioning could not split (a profile that holds one operating point) is bounded here
    # until it is learnt
    model_gap_gain: float = param(1.0, "", "adaptive: threshold added per rpm of the model-in-use gap", min=0)
    # measured: the speed error is ~0.5 rpm/mA when a load step throws the observer off
    s_gain_rpm_per_ma: float = param(1.0, "rpm/mA", "adaptive: threshold added per mA of |i_hat - i| above the "
                                                    "deadband", min=0)
    # 5 mA RMS current noise gives |i_hat - i| ~2.2 mA RMS, peaks of 12 mA
    s_deadband_ma: float = param(15.0, "mA", "adaptive: the |i_hat - i| the current noise alone reaches", min=0)
    # the observer's speed error outlasts |i_hat - i|
    s_hold_s: float = param(0.1, "s", "adaptive: the widening's decay time constant", gt=0)
    # the residual's noise is near white at 500 Hz (~1 rpm RMS), an incipient fault grows over
    # seconds; the instant alarm keeps the raw residual; the adaptive widening low-passes the
    # current with it too
    residual_filter_s: float = param(0.1, "s", "low-pass of the signed residual both detectors evaluate (0: raw, "
                                              "the paper)", min=0)
    detector: str = param("cusum", choices=["threshold", "cusum"], doc="the detector (core/fdi.py DETECTORS)")
    # about the low-passed residual's fault-free peaks on the nominal plant (0.85 rpm at
    # residual_filter_s 0.1; the raw residual's reach 3.8); adaptive: plus the widening
    cusum_drift_rpm: float = param(0.75, "rpm", "cusum: nu, the allowance of the low-passed residual", gt=0)
    # a residual 1 rpm above the allowance alarms in 0.12 s
    cusum_h_rpm_s: float = param(0.12, "rpm s", "cusum: the alarm level of the sum", gt=0)
    # a fault faster than the low-pass (a 30 rpm burst, below the instant alarm) alarms in
    # ~10 ms instead of ~35
    fast_drift_rpm: float | None = param(3.0, "rpm", "cusum: the allowance of a second CUSUM on the raw residual "
                                                     "(null: none)", gt=0)
    fast_h_rpm_s: float = param(0.25, "rpm s", "cusum: the alarm level of the raw residual's sum", gt=0)
    policy: str = param("robust", choices=["paper", "robust"], doc="the feedback policy (core/fdi.py POLICIES)")
    debounce_s: float = param(0.0, "s", "robust: the alarm must persist this long", min=0)
    # a disconnected sensor: no debounce (robust policy), no accumulating (cusum). 4: above
    # the 0.07 N m load step's 29 rpm at 100 rpm
    instant_factor: float | None = param(4.0, "", "a raw residual above this many base thresholds alarms at once "
                                                  "(null: never)", gt=1)
    # the CUSUM re-admits below its allowance
    hysteresis: float = param(0.5, "", "threshold detector: re-admission below this fraction of the threshold",
                              gt=0, max=1)
    readmit_s: float = param(0.1, "s", "robust: the residual low this long before the sensor is trusted again",
                             min=0)
    latch: bool = param(False, doc="robust: stay on the estimate until an operator clear")


@dataclass
class SpeedLoopGains:
    gamma: float = param(5.0, "1/s^(1-alpha)", "Gamma_w", min=0)
    alpha: float = param(0.6, "", "alpha = p/q, 0 < alpha < 1 for finite time", gt=0, lt=1)
    k21: float = param(20.0, "", "kappa21", min=0)
    k22: float = param(200.0, "", "kappa22", min=0)


@dataclass
class CurrentLoopGains:
    gamma: float = param(150.0, "", "Gamma_i", min=0)
    beta: float = param(0.6, "", "beta = p/q, 0 < beta < 1", gt=0, lt=1)
    k31: float = param(10.0, "", "kappa31", min=0)
    k32: float = param(500.0, "", "kappa32", min=0)
    di_ref_filter_s: float = param(0.004, "s", "time constant of the filtered difference giving di_ref/dt", gt=0)


@dataclass
class PiGains:
    """Tuned on the default plant for a fair baseline: speed loop crossover ~47 rad/s
    (kp_w Kt/J), current loop ~300 rad/s (kp_i/L)."""

    kp_w: float = param(0.5, "A s/rad", min=0)
    ki_w: float = param(5.0, "A/rad", min=0)
    kp_i: float = param(3.0, "V/A", min=0)
    ki_i: float = param(300.0, "V/(A s)", min=0)


@dataclass
class SmcGains:
    k_w: float = param(400.0, "rad/s^2", "switching gain of the speed surface", min=0)
    phi_w: float = param(4.0, "rad/s", "boundary layer of the speed surface", gt=0)
    # k_i h / phi_i < 2 for a stable discrete loop
    k_i: float = param(100.0, "A/s", "switching gain of the current surface", min=0)
    phi_i: float = param(0.2, "A", "boundary layer of the current surface", gt=0)


@dataclass
class ControllerConfig:
    kind: str = param("itsm", choices=["itsm", "pi", "smc"])
    # at a longer core.period_s the current loop's gains are scaled to move the current each
    # sample as they do at this one (controllers.period_scaling); at it or shorter, as written
    design_period_s: float = param(0.002, "s", "the control period the gains are drawn for", gt=0)
    speed: SpeedLoopGains = field(default_factory=SpeedLoopGains)
    current: CurrentLoopGains = field(default_factory=CurrentLoopGains)
    pi: PiGains = field(default_factory=PiGains)
    smc: SmcGains = field(default_factory=SmcGains)


@dataclass
class ThermalModelConfig:
    """The winding's temperature from its own heat (core/thermal.py): the in-use R follows it."""

    # computed from the measured current: no speed-sensor term
    enabled: bool = param(True, doc="the in-use R follows the winding's temperature")
    alpha: float = param(nominal("alpha"), "1/K", "the winding's resistance coefficient (copper)", min=0, max=0.01)
    R_th: float = param(nominal("R_th"), "K/W", "winding-to-ambient thermal resistance", gt=0)
    C_th: float = param(nominal("C_th"), "J/K", "winding heat capacity (~30 g of copper)", gt=0)
    T_amb: float = param(nominal("T_amb"), "degC", "ambient: model.R is the resistance at this temperature",
                         min=-50, max=150)
    T_start: float | None = param(None, "degC", "the winding's temperature at start (null: T_amb)", min=-50, max=250)


@dataclass
class RlsConfig:
    """Online identification of R (and Kb) while the sensor is trusted."""

    RENAMED: ClassVar[dict[str, str]] = {"min_current": "min_current_a"}

    enabled: bool = param(True)
    identify_kb: bool = param(True, doc="also identify Kb (needs speed excitation: the start-up ramp gives it)")
    # memory h / (1 - lambda) = 1 s at 2 ms
    forgetting: float = param(0.998, "", "lambda during commissioning", gt=0.9, max=1.0)
    # a memory much longer than a fault's growth and shorter than the winding's thermal time
    # constant tracks a warming motor without learning a sensor fault into R
    tracking_forgetting: float | None = param(0.9998, "", "lambda after commissioning (null: forgetting)",
                                              gt=0.9, max=1.0)
    freeze_fraction: float = param(0.5, "", "freeze while the filtered residual exceeds this fraction of the "
                                            "threshold", gt=0, max=1)
    freeze_filter_s: float = param(0.1, "s", "time constant of the residual filter the freeze decision uses", gt=0)
    # a warming winding moves R through core.thermal; this is what that model gets wrong, and a
    # sensor fault is learnt at most this fast
    max_rate_per_s: float | None = param(0.001, "1/s", "after commissioning: the in-use estimates' rate limit, "
                                                       "of nominal (null: none)", gt=0)
    min_current_a: float = param(0.05, "A", "no update below this |i| (no information on R)", min=0)
    bounds: float = param(0.5, "", "estimates are kept within +-bounds of nominal (fraction)", gt=0, max=0.9)
    # the sensor is trusted at commissioning: a model error larger than the threshold is learnt
    # instead of alarmed
    commissioning_s: float = param(3.0, "s", "learn for this long from start whatever the residual, detection "
                                            "inhibited", min=0, max=600)


@dataclass
class ReferenceConfig:
    """Speed reference profile (rpm, s). See smofc_daemon/core/reference.py."""

    profile: str = param("ramp_hold", choices=list(choice_names("SPEED_REF", "profile")))
    speed_rpm: float = param(100.0, "rpm", "target / amplitude", min=-3000, max=3000)
    start_s: float = param(0.0, "s", min=0)
    ramp_s: float = param(2.0, "s", "ramp time (ramp_hold, trapezoid)", gt=0)
    hold_s: float = param(4.0, "s", "hold time (trapezoid, reversal, staircase step)", gt=0)
    accel_rpm_s: float = param(1000.0, "rpm/s", "reversal acceleration", gt=0)
    period_s: float = param(2.0, "s", "sine period", gt=0)
    offset_rpm: float = param(0.0, "rpm", "sine offset", min=-3000, max=3000)
    steps: int = param(4, "", "staircase: number of steps", min=1, max=100)


@dataclass
class CoreConfig:
    """The control core. ``preset`` (core/presets.py) fills every key the config leaves out:
    ``robust`` (the default: these dataclass defaults) or ``paper``."""

    RENAMED: ClassVar[dict[str, str]] = {"period": "period_s"}

    preset: str = param("robust", choices=list(PRESETS), doc="robust (the default) or paper (the paper's settings)")
    period_s: float = param(0.002, "s", "control period", gt=0, max=0.1)
    model: ModelParams = field(default_factory=ModelParams)
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    fdi: FdiConfig = field(default_factory=FdiConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    rls: RlsConfig = field(default_factory=RlsConfig)
    thermal: ThermalModelConfig = field(default_factory=ThermalModelConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)

    @staticmethod
    def prepare(data: dict[str, Any], prefix: str) -> dict[str, Any]:
        """The preset's values under the keys ``data`` gives (from_dict calls this first)."""
        name = data.get("preset", "robust")
        if name not in PRESETS:
            key = f"{prefix}.preset" if prefix else "preset"
            raise ConfigError(f"{key}: {name!r} is not allowed (allowed: one of {', '.join(PRESETS)})")
        return deep_merge(PRESETS[name], data)

    def for_axis(self, keys: dict[str, Any], prefix: str) -> CoreConfig:
        """An axis's core: these settings with the axis's ``keys`` over them; an axis that
        names another preset starts from that preset instead. A bad key is a ConfigError
        under ``prefix`` (``axes[1].core``)."""
        own = keys.get("preset", self.preset) != self.preset
        data = dict(keys) if own else deep_merge(to_dict(self), keys)
        core: CoreConfig = from_dict(CoreConfig, data, prefix)
        return core

    def validate(self, prefix: str) -> None:
        if self.fdi.threshold_mode == "relative" and self.fdi.threshold_floor_rpm <= 0:
            raise ConfigError(f"{prefix}fdi.threshold_floor_rpm: must be > 0 in relative mode")

"""Configuration of the control core (shared by the daemon and the simulator).

Units: SI (rad/s, A, V, s) unless a key says rpm.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from smofc_common.config import ConfigError, deep_merge, param
from smofc_daemon.core.presets import PRESETS
from smofc_protocol.protocol import choice_names


@dataclass
class ModelParams:
    """The controller's nominal model of the plant (eq. 1-2): what it believes, not the truth."""

    R: float = param(1.01, "ohm", gt=0)
    L: float = param(10e-3, "H", gt=0)
    Kt: float = param(0.0612, "N m/A", gt=0)
    Kb: float = param(0.0612, "V s/rad", gt=0)
    J: float = param(6.5e-4, "kg m^2", gt=0)
    B: float = param(1e-4, "N m s/rad", min=0)
    Tc: float = param(0.02, "N m", "nominal Coulomb friction (observer feed-forward)", min=0)
    friction_eps: float = param(0.05, "rad/s", "zero-speed smoothing of the friction model", gt=0)
    v_max: float = param(24.0, "V", "amplifier rail: the voltage command saturates here", gt=0)
    command_delay: float = param(500e-6, "s", "sample -> command latency: the old voltage holds this long into each "
                                              "step", min=0)
    i_max: float = param(4.0, "A", "current reference limit", gt=0)


@dataclass
class ObserverConfig:
    """The speed observer: ``kind`` picks one of core/observer.py OBSERVERS; the gains
    below are the generalised super-twisting observer's (Moreno & Osorio 2012)."""

    kind: str = param("super_twisting", choices=["super_twisting"])
    k1: float = param(8.0, "(rad/s)/A^0.5", "kappa11: gain of the |s|^1/2 term", gt=0)
    k2: float = param(80.0, "(rad/s^2)", "kappa12: gain of the integral (sign) term; must exceed the unmodelled "
                                         "acceleration", gt=0)
    k3: float = param(0.0, "1/A^0.5", "kappa13: linear-term weight of phi1/phi2", min=0)
    acceleration_feedforward: bool = param(True, doc="feed the model acceleration (Kt i - B w - Tc)/J into the "
                                                     "integral state")
    load_adaptation: float = param(20.0, "1/s", "rate at which the persistent part of the unmodelled torque is learnt "
                                                "into a_ff (0: off)", min=0, max=100)
    max_unmodelled_accel: float = param(20.0, "rad/s^2", "bound C on |dw/dt - a_ff| the gains must dominate (start-up "
                                                         "check)", gt=0)


@dataclass
class FdiConfig:
    """Residual evaluation and feedback switching (paper Sec. III-B, and ours)."""

    threshold_rpm: float = param(8.0, "rpm", "absolute threshold (threshold_mode: absolute)", gt=0)
    threshold_mode: str = param("adaptive", choices=["absolute", "relative", "adaptive"],
                                doc="adaptive: threshold_rpm widened while the observer is off its sliding set")
    threshold_percent: float = param(8.0, "%", "of |w_ref| (threshold_mode: relative)", gt=0, max=100)
    threshold_floor_rpm: float = param(4.0, "rpm", "lowest relative threshold (low speed)", gt=0)
    speed_uncertainty_percent: float = param(
        0.0,
        "%",
        "adaptive: threshold added per |w_ref| (what a Kb = Kt error "
        "the identification has not removed leaves in the estimate)",
        min=0,
        max=50,
    )
    resistance_uncertainty_percent: float = param(0.5, "%", "adaptive: the R error the online identification "
                                                  "leaves, as a threshold of this share of R |i| / Kb (i low-passed): "
                                                  "its 10 s memory behind a drift of 0.05 %/s", min=0, max=50)
    current_transient_rpm_per_a: float = param(8.0, "rpm/A", "adaptive: threshold added per A of |i_f - i_slow| "
                                               "(i_f: the current low-passed as the residual; an R error the "
                                               "identification has not removed biases the estimate by dR i/Kb; the "
                                               "slow part is learnt, the transient part is bounded here: 8 rpm/A = 5 % "
                                               "of R / Kb)", min=0)
    current_slow_s: float = param(2.0, "s", "adaptive: time constant of i_slow", gt=0)
    model_gap_gain: float = param(1.0, "", "adaptive: threshold added per rpm of the gap between the model in use and "
                                  "the identifier's least-squares one, |(Kb - Kb_ls) w + (R - R_ls) i| / Kb: the "
                                  "in-use model follows at rls.max_rate_per_s, so a model error the commissioning "
                                  "could not split (a profile that holds one operating point) is bounded here until "
                                  "it is learnt", min=0)
    s_gain_rpm_per_ma: float = param(1.0, "rpm/mA", "adaptive: threshold added per mA of the observer's current "
                                     "error |i_hat - i| above the deadband (measured: the speed error is ~0.5 rpm/mA "
                                     "when a load step throws the observer off)", min=0)
    s_deadband_ma: float = param(15.0, "mA", "adaptive: |i_hat - i| the current noise alone reaches (5 mA RMS noise: "
                                 "~2.2 mA RMS, peaks of 12 mA)", min=0)
    s_hold_s: float = param(0.1, "s", "adaptive: the widening decays with this time constant after the observer is "
                            "back (its speed error outlasts |i_hat - i|)", gt=0)
    residual_filter_s: float = param(0.1, "s", "time constant of the first-order low-pass on the signed residual "
                                     "w_meas - w_hat (and on the current in the adaptive widening) that both "
                                     "detectors evaluate; the instant alarm keeps the raw residual. The residual's "
                                     "noise is near white at 500 Hz (~1 rpm RMS), an incipient fault grows over "
                                     "seconds. 0: the raw residual (the paper)", min=0)
    detector: str = param("cusum", choices=["threshold", "cusum"])
    cusum_drift_rpm: float = param(0.75, "rpm", "nu: allowance of the low-passed residual per sample (adaptive: plus "
                                   "the threshold's widening): about its fault-free peaks on the nominal plant (0.85 "
                                   "rpm at residual_filter_s 0.1; the raw residual's reach 3.8)", gt=0)
    cusum_h_rpm_s: float = param(0.12, "rpm s", "alarm level of the CUSUM sum: a residual 1 rpm above the allowance "
                                 "alarms in 0.12 s", gt=0)
    fast_drift_rpm: float | None = param(3.0, "rpm", "cusum: a second CUSUM on the raw residual with this allowance "
                                         "(plus the widening) and alarm level fast_h_rpm_s: a fault faster than the "
                                         "low-pass (a 30 rpm burst, below the instant alarm) alarms in ~10 ms instead "
                                         "of ~35 (null: none)", gt=0)
    fast_h_rpm_s: float = param(0.25, "rpm s", "alarm level of the raw residual's CUSUM", gt=0)
    policy: str = param("robust", choices=["paper", "robust"])
    debounce_s: float = param(0.0, "s", "robust: alarm must persist this long", min=0)
    instant_factor: float | None = param(4.0, "", "a residual above this many thresholds (without the adaptive "
                                         "widening) alarms at once: no debounce (robust policy), no accumulating "
                                         "(cusum); a disconnected sensor. 4: above the 0.07 N m load step's 29 rpm "
                                         "at 100 rpm (null: never)", gt=1)
    hysteresis: float = param(0.5, "", "robust, threshold detector: re-admission below this fraction of the threshold "
                              "(the CUSUM re-admits below its allowance)", gt=0, max=1)
    readmit_s: float = param(0.1, "s", "robust: residual low this long before the sensor is trusted again", min=0)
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
    k_i: float = param(100.0, "A/s", "switching gain of the current surface (k_i h / phi_i < 2 for a stable discrete "
                                     "loop)", min=0)
    phi_i: float = param(0.2, "A", "boundary layer of the current surface", gt=0)


@dataclass
class ControllerConfig:
    kind: str = param("itsm", choices=["itsm", "pi", "smc"])
    design_period_s: float = param(0.002, "s", "the control period the gains are drawn for: at a longer core.period "
                                   "the current loop's gains are scaled to move the current each sample as they do "
                                   "at this one (controllers.period_scaling); at it or shorter, as written", gt=0)
    speed: SpeedLoopGains = field(default_factory=SpeedLoopGains)
    current: CurrentLoopGains = field(default_factory=CurrentLoopGains)
    pi: PiGains = field(default_factory=PiGains)
    smc: SmcGains = field(default_factory=SmcGains)


@dataclass
class ThermalModelConfig:
    """The winding's temperature from its own heat (core/thermal.py): the in-use R follows it."""

    enabled: bool = param(True, doc="the in-use R follows the winding's temperature, computed from the measured "
                                    "current (no speed-sensor term)")
    alpha: float = param(0.00393, "1/K", "the winding's resistance coefficient (copper)", min=0, max=0.01)
    R_th: float = param(8.0, "K/W", "winding-to-ambient thermal resistance", gt=0)
    C_th: float = param(12.0, "J/K", "winding heat capacity (~30 g of copper)", gt=0)
    T_amb: float = param(25.0, "degC", "ambient: model.R is the resistance at this temperature", min=-50, max=150)
    T_start: float | None = param(None, "degC", "the winding's temperature at start (null: T_amb)", min=-50, max=250)


@dataclass
class RlsConfig:
    """Online identification of R (and Kb) while the sensor is trusted."""

    enabled: bool = param(True)
    identify_kb: bool = param(True, doc="also identify Kb (needs speed excitation: the start-up ramp gives it)")
    forgetting: float = param(
        0.998, "", "lambda during commissioning (memory h/(1 - lambda) = 1 s at 2 ms)", gt=0.9, max=1.0
    )
    tracking_forgetting: float | None = param(0.9998, "", "lambda after commissioning (null: forgetting). A memory "
                                                          "much "
                                              "longer than a fault's growth and shorter than the winding's thermal "
                                              "time constant tracks a warming motor without learning a sensor fault "
                                              "into R", gt=0.9, max=1.0)
    freeze_fraction: float = param(
        0.5, "", "freeze while the filtered residual exceeds this fraction of the threshold", gt=0, max=1
    )
    freeze_filter_s: float = param(0.1, "s", "time constant of the residual filter the freeze decision uses", gt=0)
    max_rate_per_s: float | None = param(0.001, "1/s", "after commissioning the estimates in use follow the "
                                         "least-squares ones at most this fraction of nominal a second (null: no "
                                         "limit). A warming winding moves R through core.thermal; this is what that "
                                         "model gets wrong, and a sensor fault is learnt at most this fast", gt=0)
    min_current: float = param(0.05, "A", "no update below this |i| (no information on R)", min=0)
    bounds: float = param(0.5, "", "estimates are kept within +-bounds of nominal (fraction)", gt=0, max=0.9)
    commissioning_s: float = param(3.0, "s", "learn for this long from start whatever the residual, with detection "
                                   "inhibited (the sensor is trusted at commissioning; a model error larger than the "
                                   "threshold is learnt instead of alarmed)", min=0, max=600)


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

    preset: str = param("robust", choices=list(PRESETS), doc="robust (the default) or paper (the paper's settings)")
    period: float = param(0.002, "s", "control period", gt=0, max=0.1)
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

    def validate(self, prefix: str) -> None:
        if self.fdi.threshold_mode == "relative" and self.fdi.threshold_floor_rpm <= 0:
            raise ConfigError(f"{prefix}fdi.threshold_floor_rpm: must be > 0 in relative mode")

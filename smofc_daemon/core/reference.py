"""Speed reference profiles: w_ref(t) and its derivative, analytic (rad/s, rad/s^2).

``ramp_hold`` is the paper's 0 -> 100 rpm ramp-and-hold; ``reversal`` its -500 <-> +500 rpm
test (Fig. 7). Steps have a zero derivative (the impulse is left to the feedback).
"""

from __future__ import annotations

import math
from typing import Any

from smofc_daemon.core.config import ReferenceConfig

from smofc_common.units import RAD_S_PER_RPM


class Reference:
    def __init__(self, cfg: ReferenceConfig):
        self.cfg = cfg
        # the profile's numbers read once: the compiled core reads its own fields in C, a
        # dataclass's through Python's attribute lookup (the same doubles either way)
        self._profile = cfg.profile
        self._a = cfg.speed_rpm * RAD_S_PER_RPM  #: the profile's speed, rad/s
        self._start, self._ramp, self._hold = cfg.start_s, cfg.ramp_s, cfg.hold_s
        self._acc = cfg.accel_rpm_s * RAD_S_PER_RPM  #: rad/s^2
        self._om = 2 * math.pi / cfg.period_s  #: rad/s
        self._offset = cfg.offset_rpm * RAD_S_PER_RPM  #: rad/s
        self._steps = cfg.steps

    def __call__(self, t: float) -> tuple[float, float]:
        """(w_ref rad/s, dw_ref/dt rad/s^2) at time ``t`` s."""
        return self.at(t)

    def at(self, t: float) -> tuple[float, float]:
        """:meth:`__call__` by name: what the compiled core calls (a method, called in C;
        a ``__call__`` goes through Python's call protocol)."""
        a = self._a
        tau = t - self._start
        p = self._profile
        ramp, hold = self._ramp, self._hold
        if p == "stop" or tau < 0:
            return 0.0, 0.0
        if p == "step":
            return a, 0.0
        if p == "ramp_hold":
            if tau < ramp:
                return a * tau / ramp, a / ramp
            return a, 0.0
        if p == "trapezoid":
            cyc = 2 * ramp + 2 * hold
            x = tau % cyc
            if x < ramp:
                return a * x / ramp, a / ramp
            if x < ramp + hold:
                return a, 0.0
            if x < 2 * ramp + hold:
                return a * (1 - (x - ramp - hold) / ramp), -a / ramp
            return 0.0, 0.0
        if p == "reversal":
            acc = self._acc
            t_up = a / acc  # 0 -> +a first
            if tau < t_up:
                return acc * tau, acc
            x = tau - t_up
            t_rev = 2 * a / acc
            half = hold + t_rev
            k, y = divmod(x, half)
            sign = 1.0 if int(k) % 2 == 0 else -1.0
            if y < hold:
                return sign * a, 0.0
            y -= hold
            return sign * (a - acc * y), -sign * acc
        if p == "sine":
            om = self._om
            return self._offset + a * math.sin(om * tau), a * om * math.cos(om * tau)
        if p == "staircase":
            n = self._steps
            j = int(tau // hold) % (2 * n)
            level = j + 1 if j < n else 2 * n - j - 1
            return a * level / n, 0.0
        raise ValueError(f"unknown profile {p!r}")


class Rejoin(Reference):
    """``ref`` taken up again from the measured speed ``w0`` (rad/s) at ``t0`` (s): a straight
    blend into it over ``duration`` s, so that a restart after a SAFE_STOP asks for no speed
    step (bumpless); the profile's own time runs on throughout. A Reference itself: the
    core takes either (and the compiled core checks that it is one)."""

    def __init__(self, ref: Reference, w0: float, t0: float, duration: float) -> None:
        super().__init__(ref.cfg)
        self.ref, self.w0, self.t0, self.duration = ref, w0, t0, duration

    def at(self, t: float) -> tuple[float, float]:
        w, dw = self.ref.at(t)
        T = self.duration
        x = (t - self.t0) / T if T > 0 else 1.0
        if x >= 1.0:
            return w, dw
        x = max(x, 0.0)
        return self.w0 + (w - self.w0) * x, dw * x + (w - self.w0) / T


#: SPEED_REF parameter order per profile (the frame carries floats in this order).
PROFILE_PARAMS: dict[str, tuple[str, ...]] = {
    "stop": (),
    "step": ("speed_rpm",),
    "ramp_hold": ("speed_rpm", "ramp_s"),
    "trapezoid": ("speed_rpm", "ramp_s", "hold_s"),
    "reversal": ("speed_rpm", "accel_rpm_s", "hold_s"),
    "sine": ("speed_rpm", "period_s", "offset_rpm"),
    "staircase": ("speed_rpm", "steps", "hold_s"),
}
if list(PROFILE_PARAMS) != ReferenceConfig.__dataclass_fields__["profile"].metadata["choices"]:
    raise RuntimeError("PROFILE_PARAMS and the DBC's SPEED_REF.profile value table disagree")


def reference_from_params(profile: str, params: dict[str, float], start_s: float) -> ReferenceConfig:
    """A validated ReferenceConfig (ConfigError names the parameter) for a runtime change."""
    from smofc_common.config import ConfigError, from_dict

    if profile not in PROFILE_PARAMS:
        raise ConfigError(f"profile: {profile!r} is not allowed (allowed: {', '.join(PROFILE_PARAMS)})")
    data: dict[str, Any] = {"profile": profile, "start_s": start_s}
    for k, v in params.items():
        if k not in PROFILE_PARAMS[profile]:
            raise ConfigError(f"{profile}.{k}: unknown parameter (allowed: "
                              f"{', '.join(PROFILE_PARAMS[profile]) or 'none'})")
        data[k] = int(v) if k == "steps" and float(v).is_integer() else v
    rc: ReferenceConfig = from_dict(ReferenceConfig, data)
    return rc

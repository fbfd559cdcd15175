"""The super-twisting observer against a prescribed speed w(t) (no mechanics)."""

from __future__ import annotations

import math
import random

import pytest

from smofc_daemon.core.config import ModelParams, ObserverConfig
from smofc_daemon.core.observer import SuperTwistingObserver, check_gains

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep

RPM = 60 / (2 * math.pi)
H = 0.002


def electrical_run(wfun, cfg: ObserverConfig, duration: float, noise: float = 0.0, seed: int = 1):
    """Eq. (1) solved exactly per 50 us for a prescribed w(t) and a varying voltage; the
    observer sees i every 2 ms. Returns [(t, w_true, w_hat)]."""
    m = ModelParams()
    obs = SuperTwistingObserver(m, cfg, H)
    rng = random.Random(seed)
    dt = H / 40
    ad = math.exp(-m.R / m.L * dt)
    i, t, out = 0.0, 0.0, []
    for _ in range(int(round(duration / H))):
        v = 2.0 + 1.0 * math.sin(3.0 * t) + 0.5 * math.sin(17.0 * t)
        for _ in range(40):
            w = wfun(t + dt / 2)
            i = ad * i + (1 - ad) / m.R * (v - m.Kb * w)
            t += dt
        # the observer knows the voltage it held over the step (no command delay here)
        w_hat = obs.update(i + (rng.gauss(0.0, noise) if noise else 0.0), v)
        out.append((t, wfun(t), w_hat))
    return out


def pure_sta(accel_bound: float) -> ObserverConfig:
    """No feed-forward: the STA alone must follow dw/dt, so k2/2 > |dw/dt|max with margin
    and k1 from the Davila-Fridman-Levant condition (check_gains)."""
    k2 = 2.4 * accel_bound
    cfg = ObserverConfig(k2=k2, k1=1.0, acceleration_feedforward=False, max_unmodelled_accel=accel_bound)
    alp = k2 / 2
    lam = math.sqrt(2 / (alp - accel_bound)) * (alp + accel_bound) * 1.1
    cfg.k1 = lam / math.sqrt(0.0612 / 0.010)
    assert check_gains(ModelParams(), cfg) == []
    return cfg


def test_constant_speed_converges_in_finite_time_and_does_not_chatter():
    """Noise off: the implicit step lands on the sliding set and stays; ripple < 0.05 rpm
    (the issue). 0.05 rpm is far above the 50 us plant integration error."""
    w0 = 100 / RPM
    run = electrical_run(lambda t: w0, pure_sta(50.0), 3.0)
    err = [(t, (wh - w) * RPM) for t, w, wh in run]
    t_conv = next(t for t, e in err if all(abs(x) < 0.05 for _, x in err if _ >= t))
    assert t_conv < 1.0  # converged, in finite time, and stayed
    tail = [e for t, e in err if t > t_conv]
    assert max(tail) - min(tail) < 0.05


@pytest.mark.parametrize(
    "name,wfun,accel",
    [
        ("sine", lambda t: (100 + 50 * math.sin(2 * math.pi * t)) / RPM, 50 * 2 * math.pi / RPM),
        ("ramps", lambda t: (100 * (t % 2.0) if (t % 4.0) < 2.0 else 200 - 100 * (t % 2.0)) / RPM, 100 / RPM),
        ("reversal", lambda t: 500 / RPM * math.sin(2 * math.pi * t / 2.0), 500 * math.pi / RPM),
    ],
)
def test_known_speed_is_tracked_within_one_sample_of_motion(name, wfun, accel):
    """Bound: the current at sample k carries the speed of the step before it, so a
    sampled observer cannot beat |w_hat - w| <= h |dw/dt|max (plus 0.05 rpm)."""
    run = electrical_run(wfun, pure_sta(accel), 6.0)
    bound = H * accel * RPM + 0.05
    tail = [abs(wh - w) * RPM for t, w, wh in run if t > 1.5]
    assert max(tail) <= bound, (max(tail), bound)


def test_noise_sets_the_accuracy_at_constant_speed():
    """5 mA current noise (the drive default) at 100 rpm: RMS error < 1 rpm with the
    default gains; a 8x larger integral gain pays for its speed with noise."""
    w0 = 100 / RPM
    default = electrical_run(lambda t: w0, ObserverConfig(acceleration_feedforward=False), 6.0, noise=0.005)
    rms = math.sqrt(sum(((wh - w) * RPM) ** 2 for t, w, wh in default if t > 1) / len(default[500:]))
    assert rms < 1.0
    loud = electrical_run(lambda t: w0, pure_sta(400.0), 6.0, noise=0.005)
    rms_loud = math.sqrt(sum(((wh - w) * RPM) ** 2 for t, w, wh in loud if t > 1) / len(loud[500:]))
    assert rms_loud > 2 * rms


def test_gain_check_names_the_gain_and_the_bound():
    bad = check_gains(ModelParams(), ObserverConfig(k2=30.0))
    assert len(bad) == 1 and bad[0].startswith("observer.k2: 30 is too small") and "C = 20" in bad[0]
    bad = check_gains(ModelParams(), ObserverConfig(k1=1.0))
    assert bad and bad[0].startswith("observer.k1: 1 is too small")
    assert check_gains(ModelParams(), ObserverConfig()) == []


def test_command_delay_is_modelled():
    """The old voltage holds for command_delay into the step: an observer told so is
    exact where one that assumes a whole-step hold is biased."""
    m = ModelParams(command_delay_s=0.0005)
    w0 = 50 / RPM
    cfg = ObserverConfig(acceleration_feedforward=False)
    aware, naive = SuperTwistingObserver(m, cfg, H), SuperTwistingObserver(m, cfg, H)
    i, dt, v_old = 0.0, H / 40, 0.0
    ad = math.exp(-m.R / m.L * dt)
    errs_aware, errs_naive = [], []
    for k in range(1500):
        v = 3.0 + (0.5 if k % 2 else -0.5)  # a chattering command
        for j in range(40):
            vv = v_old if j < 10 else v
            i = ad * i + (1 - ad) / m.R * (vv - m.Kb * w0)
        errs_aware.append(abs(aware.update(i, v, v_old) - w0) * RPM)
        errs_naive.append(abs(naive.update(i, v) - w0) * RPM)
        v_old = v
    assert max(errs_aware[500:]) < 0.01
    assert max(errs_naive[500:]) > 5 * max(errs_aware[500:])

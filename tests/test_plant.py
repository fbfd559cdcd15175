"""The plant model against physics and against an independent integration of eq. (1)-(2)."""

from __future__ import annotations

import dataclasses
import math
import random

import pytest

from hw.plant import Plant, expm
from hw.params import AmplifierParams, FrictionParams, LoadEvent, PlantParams, ScaleParams, ThermalParams

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep

#: eq. (1)-(2) alone: no friction, no ripple, R held at ambient (the winding's warming,
#: R(T), is a nonlinearity of its own, tested below)
NO_NONLINEAR = dict(friction=FrictionParams(Tc=0.0, Ts=0.0), ripple=[], thermal=ThermalParams(enabled=False))


def linear_plant(**kw) -> Plant:
    return Plant(PlantParams(**{**NO_NONLINEAR, **kw}))


def test_steady_speed_matches_the_dc_gain():
    """Eq. (1)-(2) at rest: w = Kt V / (R B + Kt Kb). The issue allows 0.5 %."""
    p = linear_plant()
    m = p.p.motor
    p.advance(6.0, 3.0)  # > 15 mechanical time constants (J R / (R B + Kt Kb) = 0.17 s)
    expected = m.Kt * 6.0 / (m.R * m.B + m.Kt * m.Kb)
    assert p.state.w == pytest.approx(expected, rel=0.005)
    # and the current settles to what the torque balance needs: Kt i = B w
    assert p.state.i == pytest.approx(m.B * expected / m.Kt, rel=0.005)


def _rk4_reference(m, v: float, t_end: float, dt: float = 5e-6):
    """Independent integration of eq. (1)-(2), classical RK4 at 5 us."""

    def f(i, w):
        return (-(m.R / m.L) * i - (m.Kb / m.L) * w + v / m.L, (m.Kt / m.J) * i - (m.B / m.J) * w)

    i = w = 0.0
    out = []
    n_sample = int(round(0.002 / dt))
    for k in range(int(round(t_end / dt))):
        k1 = f(i, w)
        k2 = f(i + dt / 2 * k1[0], w + dt / 2 * k1[1])
        k3 = f(i + dt / 2 * k2[0], w + dt / 2 * k2[1])
        k4 = f(i + dt * k3[0], w + dt * k3[1])
        i += dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        w += dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        if (k + 1) % n_sample == 0:
            out.append((i, w))
    return out


@pytest.mark.parametrize("substep_us", [50.0, 500.0])
def test_step_response_matches_an_independent_integration(substep_us):
    """The exact-ZOH sub-steps agree with RK4 at 5 us to 1e-6 of the final value:
    with no nonlinear torque the ZOH solution is exact, whatever the sub-step.
    (The current limit is raised out of the way: a 6 V step draws 5.9 A at first.)"""
    p = linear_plant(substep_us=substep_us, amplifier=AmplifierParams(max_current_a=50.0))
    ref = _rk4_reference(p.p.motor, 6.0, 0.5)
    w_final, i_peak = ref[-1][1], max(abs(x[0]) for x in ref)
    for i_ref, w_ref in ref:
        p.advance(6.0, 0.002)
        assert abs(p.state.w - w_ref) < 1e-6 * w_final
        assert abs(p.state.i - i_ref) < 1e-6 * i_peak


def test_current_limit_and_voltage_rails():
    p = linear_plant()
    peak = 0.0
    for _ in range(200):  # 24 V into a stalled motor would draw 24 A
        p.advance(24.0, 0.002)
        peak = max(peak, p.state.i)
    assert peak <= 4.0 * 1.01
    assert peak > 3.9
    p2 = linear_plant()
    p2.advance(40.0, 0.01)
    assert p2.voltage_saturated and p2.voltage_applied <= 24.0
    p3 = linear_plant(amplifier=AmplifierParams(max_current_a=50.0))
    p3.advance(5.0, 0.01)
    assert not p3.voltage_saturated and not p3.current_limited
    assert p3.voltage_applied == pytest.approx(5.0)


def test_friction_holds_below_breakaway_and_lets_go_above():
    """Breakaway at V = R Ts / Kt = 0.43 V for the defaults."""
    below, above = Plant(PlantParams(ripple=[])), Plant(PlantParams(ripple=[]))
    below.advance(0.3, 2.0)
    above.advance(1.0, 2.0)
    rpm = 60 / (2 * math.pi)
    assert abs(below.state.w) * rpm < 1.0  # only the creep of the tanh smoothing
    assert above.state.w * rpm > 50.0
    # Coulomb friction costs speed: (Kt/R) V - Tc = (B + Kt Kb / R) w at steady state
    m, f = above.p.motor, above.p.friction
    expected = (m.Kt / m.R * 1.0 - f.Tc) / (m.B + m.Kt * m.Kb / m.R)
    assert above.state.w == pytest.approx(expected, rel=0.01)


def test_friction_is_smooth_and_odd_through_zero():
    p = Plant(PlantParams())
    ws = [k * 1e-3 for k in range(-300, 301)]
    tf = [p.friction_torque(w) for w in ws]
    assert all(abs(a + b) < 1e-15 for a, b in zip(tf, reversed(tf)))
    assert max(abs(b - a) for a, b in zip(tf, tf[1:])) < 0.026 * 1e-3 / 0.05 * 1.01  # Ts/eps slope bound


def test_load_step_lowers_speed_by_the_static_gain():
    load = LoadEvent(kind="step", at_s=3.0, magnitude=0.05)
    p = linear_plant(loads=[load])
    p.advance(6.0, 3.0)
    w_before = p.state.w
    p.advance(6.0, 2.0)
    m = p.p.motor
    drop = 0.05 / (m.B + m.Kt * m.Kb / m.R)
    assert w_before - p.state.w == pytest.approx(drop, rel=0.01)


def test_pulse_and_periodic_loads():
    p = linear_plant(loads=[LoadEvent(kind="pulse", at_s=0.5, magnitude=0.1, duration_s=0.2),
                            LoadEvent(kind="periodic", at_s=0.0, magnitude=0.02, period_s=0.1, shape="square")])
    assert p.load(0.625) == pytest.approx(0.12) and p.load(0.825) == pytest.approx(0.02)
    assert p.load(0.075) == pytest.approx(-0.02)


def test_ripple_depends_on_position():
    p = Plant(PlantParams(friction=FrictionParams(Tc=0.0, Ts=0.0)))
    assert p.ripple_torque(math.pi / 2) == pytest.approx(0.003 + 0.0015 * math.sin(10 * math.pi))
    p.advance(6.0, 2.0)
    speeds = []
    for _ in range(500):
        p.advance(6.0, 0.002)
        speeds.append(p.state.w)
    assert max(speeds) - min(speeds) > 0.01  # the belt ripple shows in the speed


def test_parameter_scaling():
    p = linear_plant(scale=ScaleParams(r_scale=1.3, k_scale=0.9, j_scale=2.0))
    assert p.R == pytest.approx(1.313) and p.Kt == pytest.approx(0.05508) and p.J == pytest.approx(1.3e-3)
    p.advance(6.0, 5.0)
    assert p.state.w == pytest.approx(p.Kt * 6 / (p.R * p.B + p.Kt * p.Kb), rel=0.005)


def test_thermal_model_raises_resistance_towards_its_steady_state():
    th = ThermalParams(enabled=True, R_th=8.0, C_th=0.5)  # tau = 4 s to keep the test short
    p = Plant(PlantParams(**{**NO_NONLINEAR, "thermal": th}, substep_us=500.0,
                          loads=[LoadEvent(kind="step", magnitude=0.15)]))  # draws ~2.5 A
    for _ in range(15000):  # 30 s = 7.5 thermal time constants
        p.advance(8.0, 0.002)
    i = p.state.i
    # steady: T - T_amb = i^2 R R_th with R = R0 (1 + alpha (T - T_amb))
    dT = p.state.temp - th.T_amb
    assert dT > 20.0
    assert dT == pytest.approx(i * i * p.R * th.R_th, rel=0.02)
    assert p.R == pytest.approx(1.01 * (1 + th.alpha * dT), rel=1e-9)


def test_expm_against_closed_form():
    import numpy as np

    a = np.array([[0.0, 1.0], [-4.0, 0.0]])  # harmonic oscillator, omega = 2
    e = expm(a * 0.7)
    assert e[0, 0] == pytest.approx(math.cos(1.4), abs=1e-12)
    assert e[0, 1] == pytest.approx(math.sin(1.4) / 2, abs=1e-12)


def test_deterministic():
    a, b = Plant(PlantParams()), Plant(PlantParams())
    for k in range(300):
        a.advance(3.0 + math.sin(k / 10), 0.002)
        b.advance(3.0 + math.sin(k / 10), 0.002)
    assert dataclasses.astuple(a.state) == dataclasses.astuple(b.state)


def test_a_long_advance_is_the_same_arithmetic_as_single_sub_steps():
    """advance() runs n sub-steps in one call of the one sub-step loop; the same numbers
    as n calls of one sub-step (state handed over through the attributes each time). The
    winding's temperature is updated once per call from the heat of its sub-steps (its
    time constant is ~100 s): with it on, the two agree to what that granularity allows."""
    cold = ThermalParams(enabled=False)
    a, b = Plant(PlantParams(thermal=cold)), Plant(PlantParams(thermal=cold))
    for k in range(400):
        v = 30.0 * math.sin(k / 25)  # through saturation and the current limit
        a.advance(v, 0.002)
        for _ in range(40):
            b.substep(v)
    assert dataclasses.astuple(a.state) == pytest.approx(dataclasses.astuple(b.state), rel=1e-12, abs=1e-12)
    warm_a, warm_b = Plant(PlantParams()), Plant(PlantParams())
    for k in range(400):
        v = 30.0 * math.sin(k / 25)
        warm_a.advance(v, 0.002)
        for _ in range(40):
            warm_b.substep(v)
    assert warm_a.state.temp > warm_a.p.thermal.T_amb + 0.1  # it did warm
    assert warm_a.state.temp == pytest.approx(warm_b.state.temp, abs=1e-4)
    assert warm_a.state.w == pytest.approx(warm_b.state.w, rel=1e-3)
    assert a.voltage_applied == pytest.approx(b.voltage_applied) and a.current_limited == b.current_limited


def test_the_sensors_gaussian_draws_are_the_standard_librarys_bit_for_bit():
    """hw/noise.py's Gauss makes random.Random.gauss's draws (the lockstep reports were
    made with those): the same doubles for the same seed, mean and spread, including a
    pair's second value pending in the generator when it takes over."""
    from hw.noise import Gauss

    for seed, pending in ((1, False), (7, True)):
        ours, theirs = random.Random(seed), random.Random(seed)
        if pending:
            ours.gauss()
            theirs.gauss()  # both hold the pair's second value now
        g = Gauss(ours)
        params = [(0.0, 0.005), (100.0, 2.0), (-3.0, 1e-9)] * 3334
        assert [g.draw(mu, s) for mu, s in params] == [theirs.gauss(mu, s) for mu, s in params]

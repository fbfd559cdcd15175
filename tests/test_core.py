"""smofc_daemon/core/core.py on its own: the step/update contract the daemon and the
simulator rely on, the feedback switch, the record, the observer interface. The core is
brought to a steady 100 rpm on hw's plant (no sensors, no bus), then fed by hand."""

from __future__ import annotations

import dataclasses
import math

import pytest

from smofc_common.units import RAD_S_PER_RPM, RPM_PER_RAD_S
from smofc_daemon.core import observer as observer_mod
from smofc_daemon.core.config import CoreConfig, ObserverConfig, RlsConfig
from smofc_daemon.core.controllers import CASCADES
from smofc_daemon.core.core import RECORD, RECORD_UNITS, ControlCore, CoreOutput, record
from smofc_daemon.core.fdi import ESTIMATED, SENSOR

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep

T_SETTLED = 4.0  # s: the default 2 s ramp to 100 rpm, and 2 s of hold


def _settled() -> tuple[ControlCore, float, float]:
    from hw.plant import Plant
    from hw.params import PlantParams

    core, plant = ControlCore(CoreConfig()), Plant(PlantParams(substep_us=500.0))
    n = int(T_SETTLED / core.h)
    for k in range(n):
        out = core.step(k * core.h, plant.state.w, plant.state.i)
        plant.advance(out.V, core.h)
        core.update()
    return core, plant.state.w, plant.state.i


def settled() -> ControlCore:
    """A fresh core at a steady 100 rpm in SENSOR mode (W, I0: the plant's last speed and
    current), run there anew each time: the run is deterministic, and the compiled core's
    classes are not copyable (~2,000 steps, milliseconds)."""
    return _settled()[0]


W, I0 = _settled()[1:]


def attributes(obj: object) -> dict:
    """Every attribute of ``obj``: its ``__dict__``, or a compiled (mypyc) class's slots."""
    names = getattr(type(obj), "__mypyc_attrs__", None)
    return {n: getattr(obj, n) for n in names} if names is not None else dict(vars(obj))


def test_step_does_not_commit_until_update():
    """The daemon sends the command between step and update: a second step without an
    update in between gives the same command (no integral moved, no held voltage)."""
    core = settled()
    t = T_SETTLED
    a = core.step(t, W, I0)
    state = (core.v_held, core.v_before, core.tick)
    core2 = settled()
    b = core2.step(t, W, I0)
    assert record(a) == record(b) and state == (core2.v_held, core2.v_before, core2.tick)
    cascade = attributes(core.cascade)  # a new dict; the integrals are floats
    core.update()
    assert core.v_held == a.V and core.v_before == state[0] and core.tick == state[2] + 1
    assert attributes(core.cascade) != cascade  # the cascade's integrals move in update, not in step


def test_the_feedback_follows_the_mode():
    """SENSOR: the cascade sees w_meas, so a different w_meas gives a different command.
    After a detection (w_meas 200 rpm off the estimate) it sees w_hat: the command no
    longer depends on w_meas at all."""
    a, b = settled(), settled()
    t = T_SETTLED
    assert a.step(t, W, I0).V != b.step(t, W + 0.5 * RAD_S_PER_RPM, I0).V
    a, b = settled(), settled()
    oa, ob = a.step(t, W + 200 * RAD_S_PER_RPM, I0), b.step(t, W - 200 * RAD_S_PER_RPM, I0)
    assert oa.mode == ob.mode == ESTIMATED and oa.event is not None and oa.event.kind == "detection"
    assert oa.V == ob.V and oa.w_hat == ob.w_hat


def test_a_non_finite_sample_gives_0_v_and_says_so():
    core = settled()
    out = core.step(T_SETTLED, W, float("nan"))
    assert not out.finite and out.V == 0.0


def test_the_record_is_in_display_units_and_in_order():
    """RECORD lists CoreOutput's record fields in declaration order; speeds in rpm."""
    core = settled()
    out = core.step(T_SETTLED, W, I0)
    assert RECORD == tuple(f.name for f in dataclasses.fields(CoreOutput) if f.metadata.get("record"))
    vals = dict(zip(RECORD, record(out)))
    assert vals["w_meas"] == pytest.approx(W * RPM_PER_RAD_S) and vals["i"] == I0 and vals["V"] == out.V
    assert vals["w_hat"] == pytest.approx(core.observer.w_hat * RPM_PER_RAD_S) and vals["i_ref"] == core.cascade.i_ref
    assert vals["sigma_w"] == core.cascade.sigma_w and vals["sigma_i"] == core.cascade.sigma_i
    assert vals["mode"] == SENSOR and RECORD_UNITS["w_ref"] == "rpm" and RECORD_UNITS["V"] == "V"


def test_missed_samples_are_crossed_a_period_at_a_time():
    """``periods`` = 3 (two samples lost): the observer takes three steps of h, the first
    with the command before the last one (held for the command delay), then the last held."""
    cfg = CoreConfig()
    core = ControlCore(cfg)
    core.observer = oracle = _Oracle(cfg.model, cfg.observer, core.h)
    core.v_before, core.v_held = 1.0, 2.0
    core.step(0.5, W, I0, periods=3)
    assert oracle.h == core.h
    assert [c for c in oracle.calls if c[0] == "update"] == [("update", I0, 2.0, 1.0), ("update", I0, 2.0, 2.0),
                                                             ("update", I0, 2.0, 2.0)]


@pytest.mark.parametrize("gap", [1, 5, 20, 25])
def test_a_long_gap_in_the_samples_raises_no_false_alarm(gap):
    """A healthy sensor and a gap of ``gap`` periods at a 50 ms period (the SocketCAN guest's
    configuration, whose missing_limit of 25 lets a loop go on across up to 1.25 s): no
    detection after it. Stepping over a 20-period gap at once gave a 3,000 rpm transient
    in the guest and about 40 rpm here, far past the threshold."""
    from hw.plant import Plant
    from hw.params import PlantParams

    core = ControlCore(dataclasses.replace(CoreConfig(), period_s=0.05))
    plant = Plant(PlantParams())
    t, v, modes = 0.0, 0.0, []
    for k in range(120):  # past the 3 s commissioning window, a gap at k = 80 (4 s), 2 s after it
        periods = gap if k == 80 else 1
        plant.advance(v, core.h * periods)
        t += core.h * periods
        out = core.step(t, plant.state.w, plant.state.i, periods=periods)
        core.update()
        v = out.V
        modes.append(out.mode)
    assert set(modes) == {SENSOR}, modes.index(ESTIMATED)


def _commissioning_run(offset_rpm: float, at: float = 0.2):
    from hw.plant import Plant
    from hw.params import PlantParams

    cfg = CoreConfig(rls=RlsConfig(enabled=True, commissioning_s=1.0))
    core, plant = ControlCore(cfg), Plant(PlantParams(substep_us=500.0))
    modes = []
    for k in range(1500):
        t = k * core.h
        out = core.step(t, plant.state.w + (offset_rpm * RAD_S_PER_RPM if t >= at else 0.0), plant.state.i)
        plant.advance(out.V, core.h)
        core.update()
        modes.append((t, out.mode, out.residual, out.threshold))
    return cfg, modes


def test_commissioning_inhibits_detection_then_lets_it_act():
    """rls.commissioning_s = 1: a 15 rpm offset (over the threshold, under instant_factor
    thresholds) raises no alarm before 1 s (a model error is being learnt, and partly is),
    and the same offset after 1 s is detected."""
    cfg, modes = _commissioning_run(15.0)
    assert all(m == SENSOR for t, m, *_ in modes if t < 1.0)
    assert any(thr < r < cfg.fdi.instant_factor * thr for t, _, r, thr in modes if 0.2 < t < 1.0)
    _, modes = _commissioning_run(15.0, at=1.2)
    assert any(m == ESTIMATED for t, m, *_ in modes if t >= 1.2)


class _Oracle(observer_mod.SpeedObserver):
    """A throw-away observer: it 'estimates' a fixed 42 rpm and records what it is told
    (a Python subclass, as a user's would be, plugged into the compiled core too)."""

    def __init__(self, model, cfg, h):
        super().__init__(model, cfg, h)
        self.h, self.calls = h, []

    def set_step(self, h):
        self.h = h

    def set_delay(self, delay):
        self.calls.append(("delay", delay))

    def set_electrical(self, R, Kb):
        self.calls.append(("electrical", R, Kb))

    def reset(self, i, w):
        pass

    @property
    def w_hat(self):
        return 42.0 * RAD_S_PER_RPM

    def update(self, i_meas, v_held, v_before=None):
        self.calls.append(("update", i_meas, v_held, v_before))
        return 42.0 * RAD_S_PER_RPM


def test_a_second_observer_is_one_class_in_the_registry(monkeypatch):
    """The core builds the observer named by ``observer.kind`` and calls only the
    interface (SpeedObserver) on it: the estimate it reports is the oracle's."""
    monkeypatch.setitem(observer_mod.OBSERVERS, "oracle", _Oracle)
    core = ControlCore(CoreConfig(observer=ObserverConfig(kind="oracle")))
    out = core.step(0.0, W, I0, command_delay=3e-4)
    core.update()
    core.step(core.h, W, I0)
    assert isinstance(core.observer, _Oracle) and out.w_hat == pytest.approx(42.0)
    assert core.observer.calls[0] == ("delay", 3e-4)
    assert core.observer.calls[-1] == ("update", I0, out.V, 0.0)
    assert observer_mod.check_gains(CoreConfig().model, ObserverConfig(kind="oracle")) == []


def test_config_choices_are_the_registries():
    """observer.kind, controller.kind and the detector's parts offer exactly what the registries build."""
    from smofc_daemon.core import fdi
    from smofc_daemon.core.config import ControllerConfig, FdiConfig

    meta = lambda cls, name: next(f for f in dataclasses.fields(cls) if f.name == name).metadata  # noqa: E731
    assert set(meta(ObserverConfig, "kind")["choices"]) == set(observer_mod.OBSERVERS)
    assert set(meta(ControllerConfig, "kind")["choices"]) == set(CASCADES)
    assert set(meta(FdiConfig, "threshold_mode")["choices"]) == set(fdi.THRESHOLD_MODELS)
    assert set(meta(FdiConfig, "detector")["choices"]) == set(fdi.DETECTORS)
    assert set(meta(FdiConfig, "policy")["choices"]) == set(fdi.POLICIES)


def test_every_record_field_reaches_the_ring_and_rerun():
    """Adding a record field is one edit: the ring and Rerun take theirs from RECORD."""
    from smofc.sim.lockstep import SIGNALS
    from smofc_daemon.telemetry.rerun_sink import SCALARS
    from smofc_daemon.telemetry.ring import FIELDS, HEAD

    assert FIELDS[len(HEAD):len(HEAD) + len(RECORD)] == RECORD
    assert set(RECORD) <= set(SCALARS.values()) and SIGNALS[1:1 + len(RECORD)] == RECORD
    assert math.isclose(RPM_PER_RAD_S * RAD_S_PER_RPM, 1.0)

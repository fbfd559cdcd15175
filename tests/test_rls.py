"""smofc_daemon/core/rls.py on its own: data that satisfies eq. (1) averaged over a step
exactly, so every tolerance below is numerical (no noise), except where a test says."""

from __future__ import annotations

import math

import pytest

from smofc_daemon.core.config import ModelParams, RlsConfig
from smofc_daemon.core.rls import ResistanceIdentifier

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep

H = 0.002
M = ModelParams()


def samples(R: float, Kb: float, n: int, w=lambda t: 10.0, i=lambda t: 0.5 + 0.3 * math.sin(7.0 * t)):
    """(i_k, V, w_mid) with V - L (i_k - i_k-1)/h = R i_mid + Kb w_mid exactly."""
    out = []
    for k in range(1, n + 1):
        i0, i1 = i((k - 1) * H), i(k * H)
        wm = w((k - 0.5) * H)
        out.append((i1, M.L * (i1 - i0) / H + R * 0.5 * (i0 + i1) + Kb * wm, wm))
    return [(i(0.0), 0.0, w(0.0))] + out


def run(rls: ResistanceIdentifier, data, trusted=True):
    moved = [rls.update(i, v, w, trusted) for i, v, w in data]
    return moved


def test_r_converges_to_the_true_resistance():
    """R 20 % above the model: the error decays with the ~1 s memory (h/(1 - lambda)), so
    after 2 s it is still above 5 % of the gap and after 12 s (e^-12) R_true to 1e-4."""
    rls = ResistanceIdentifier(
        M, RlsConfig(enabled=True, identify_kb=False, tracking_forgetting=None, max_rate_per_s=None), H
    )
    data = samples(1.2 * M.R, M.Kb, 6000)
    run(rls, data[:1001])
    assert abs(rls.R - 1.2 * M.R) > 0.05 * 0.2 * M.R
    run(rls, data[1001:])
    assert rls.R == pytest.approx(1.2 * M.R, rel=1e-4) and rls.Kb == M.Kb
    assert rls.updates == 6000


def test_r_and_kb_together_need_speed_excitation():
    """identify_kb: with speed and current both varying, R and Kb both converge."""
    rls = ResistanceIdentifier(
        M, RlsConfig(enabled=True, identify_kb=True, tracking_forgetting=None, max_rate_per_s=None), H
    )
    run(rls, samples(0.9 * M.R, 1.05 * M.Kb, 5000, w=lambda t: 50.0 + 30.0 * math.sin(1.3 * t)))
    assert rls.R == pytest.approx(0.9 * M.R, rel=1e-3) and rls.Kb == pytest.approx(1.05 * M.Kb, rel=1e-3)


def test_tracks_a_drift_with_a_memory_of_about_one_second():
    """lambda 0.998 at 2 ms: memory h/(1 - lambda) = 1 s. R steps +10 % at 2 s: 4 s
    later (4 memories, e^-4 = 2 %) the error is under 5 % of the step; 0.2 s after the
    step it has not yet followed (less than 90 %)."""
    rls = ResistanceIdentifier(
        M, RlsConfig(enabled=True, identify_kb=False, tracking_forgetting=None, max_rate_per_s=None), H
    )
    run(rls, samples(M.R, M.Kb, 1000))
    data = samples(1.1 * M.R, M.Kb, 2100)
    run(rls, data[1:101])
    early = (rls.R - M.R) / (0.1 * M.R)
    run(rls, data[101:])
    assert early < 0.9
    assert abs(rls.R - 1.1 * M.R) < 0.05 * 0.1 * M.R


def test_untrusted_samples_and_small_currents_do_not_move_it():
    rls = ResistanceIdentifier(
        M,
        RlsConfig(enabled=True, identify_kb=False, tracking_forgetting=None, max_rate_per_s=None, min_current_a=0.05),
        H,
    )
    moved = run(rls, samples(1.3 * M.R, M.Kb, 200), trusted=False)
    assert not any(moved) and rls.frozen and rls.R == M.R and rls.updates == 0
    # |i_mid| below min_current_a: no information on R, no update
    rls = ResistanceIdentifier(
        M,
        RlsConfig(enabled=True, identify_kb=False, tracking_forgetting=None, max_rate_per_s=None, min_current_a=0.05),
        H,
    )
    moved = run(rls, samples(1.3 * M.R, M.Kb, 200, i=lambda t: 0.02 * math.sin(9.0 * t)))
    assert not any(moved) and rls.R == M.R and not rls.frozen


def test_estimates_stay_within_the_bounds():
    """R three times the model: clamped at R0 (1 + bounds)."""
    rls = ResistanceIdentifier(
        M, RlsConfig(enabled=True, identify_kb=False, tracking_forgetting=None, max_rate_per_s=None, bounds=0.5), H
    )
    run(rls, samples(3.0 * M.R, M.Kb, 2000))
    assert rls.R == pytest.approx(1.5 * M.R)


def test_the_model_in_use_follows_along_the_line_to_the_least_squares_one():
    """After commissioning the in-use (R, Kb) follow (R_ls, Kb_ls) at 0.1 %/s. Held at one
    operating point (i0, w0) the data fixes only R i0 + Kb w0, and LS wanders along that
    line: R_ls 5 % down, Kb_ls up by what keeps the combination. Followed along the line,
    the estimate at that point never moves; clamped one parameter at a time, Kb (0.8 % to
    go) would arrive first and the estimate would drift by dR i0 / Kb."""
    m, cfg = ModelParams(), RlsConfig()
    rls = ResistanceIdentifier(m, cfg, 0.002)
    rls.end_commissioning()
    i0, w0 = 0.3, 10.47  # A, rad/s (100 rpm)
    rls.Ra_ls = 0.95 * m.R  # at ambient: the thermal factor is 1 here
    rls.Kb_ls = m.Kb + 0.05 * m.R * i0 / w0
    c0 = m.R * i0 + m.Kb * w0
    worst = 0.0
    for _ in range(int(60 / 0.002)):
        rls.follow()
        worst = max(worst, abs(rls.R * i0 + rls.Kb * w0 - c0) / m.Kb)
    assert rls.R == pytest.approx(rls.R_ls) and rls.Kb == pytest.approx(rls.Kb_ls)
    assert worst < 1e-9  # rad/s: the estimate at (i0, w0) did not move

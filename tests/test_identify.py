"""`smofc identify` against `smofc drive` as a real process on the local bus.

The drive's plant is scaled by factors drawn within +-30 % (R, L, Kt = Kb, J, B and the
Coulomb/static friction together); the identification must find them within the issue's
bounds (R, Kt, Kb 3 %; J 5 %; L, B, Tc 15 %), each true value inside its reported
interval, within the limits it was given; the configuration it writes must run the loop
over the bus as well as one holding the true parameters."""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import time

import pytest
import yaml

from smofc_common.config import deep_merge
from tests.support.common import SMOFC, assert_one_line_error, run_cli, wait_for, write_config
from tests.support.motors import check_accuracy, draw, plant_config, truth
from tests.support.stack import start_daemon, start_drive, wait_running

def identify(procs, node, tmp_path, channel, args=(), name="identify", timeout=120.0, extra=None):
    """Run `smofc identify` while the test's node records the drive's frames; return
    (exit code, stderr text, out dir). The config it is given gives the loop room for
    this VM's bad stretches, which are not what is tested: 50 missing samples (100 ms,
    under the test drive's watchdog) before SAFE_STOP, where the default
    10 (20 ms) stopped a run on a 26 ms stall in a fresh-clone CI run, and 10 good
    samples in a row to start on, not 50 (through a stretch of this VM losing a sample
    in 20, 50 in a row can take longer than identify's 3 s wait for the drive);
    ``extra``: more of it."""
    loop = {"missing_limit": 50, "start_ticks": 10}
    cfg = write_config(tmp_path, f"{name}.yaml", deep_merge({"can": {"interface": "localbus", "channel": channel},
                                                             "loop": loop}, extra or {}))
    out = tmp_path / name
    p = procs.start(SMOFC + ["identify", "--config", str(cfg), "--out", str(out), *args], name=name)
    deadline = time.monotonic() + timeout
    while p.poll() is None and time.monotonic() < deadline:
        node.pump(time.monotonic() + 0.2)
    assert p.poll() is not None, "identify did not finish"
    node.pump(time.monotonic() + 0.3)
    return p.returncode, open(p.log_path).read(), out


def check_limits(node, max_current: float, max_voltage: float, max_speed: float = 1500.0) -> None:
    """What the drive reported (its measured current and speed, the voltage it applied)."""
    cur = [v for _, v in node.seen["DRIVE_CURRENT"]]
    assert cur, "no DRIVE_CURRENT seen"
    assert max(abs(v["current"]) for v in cur) <= max_current
    assert max(abs(v["voltage_applied"]) for v in cur) <= max_voltage + 1e-3
    assert max(abs(v["speed_meas"]) for _, v in node.seen["DRIVE_ENCODER"]) <= max_speed


def check_outputs(res: dict, out) -> None:
    """What a run writes besides the fits: its time, limits, derived settings, report, figure."""
    assert res["duration_s"] <= 60.0
    assert set(res["limits"]) >= {"max_current_a", "max_voltage_v", "max_speed_rpm"}
    assert {"observer", "controller_pi", "fdi"} <= set(res["derived"])
    assert (out / "report.md").exists() and (out / "fig_fits.png").read_bytes()[:4] == b"\x89PNG"


def test_identify_dry_run_finds_a_motor_within_the_bounds_and_writes_no_configuration(bus_env, channel, procs,
                                                                                      tmp_path):
    """Seed 3's motor with --dry-run (seed 1's is identified for real in the test below,
    seed 2's in lockstep, tests/test_identify_lost_samples.py): the fits within the bounds,
    the limits held, the report written, no identified.yaml."""
    f = draw(3)
    drive, node = start_drive(procs, tmp_path, channel, plant_config(f))
    with node:
        code, log, out = identify(procs, node, tmp_path, channel, ("--dry-run", "--json"))
        assert code == 0, log[-3000:]
        check_limits(node, 2.0, 12.0)
    res = json.loads((out / "identification.json").read_text())
    assert json.loads(log.strip().splitlines()[-1]) == res  # --json: the same on stdout, last
    check_accuracy(res, f)
    check_outputs(res, out)
    assert not (out / "identified.yaml").exists()


def _closed_loop(node, seconds: float) -> tuple[float, set, int]:
    """Record ``seconds`` of a running loop: (the estimate's RMS against the drive's true
    speed, rpm: the median over its 1 s windows after the first 6 s; the modes seen;
    switches to the estimate). The median of windows, not the RMS of the whole: a stall
    of this VM (missed samples, the estimate up to ~5 rpm off for a few ticks) lands in
    one run and not the other and moves the whole's RMS by ~30 % (1.25 against 0.95 in a
    CI run), while a model error biases every window."""
    node.clear()
    node.pump(time.monotonic() + seconds)
    status = {v["counter"]: v for _, v in node.seen["CTRL_STATUS"]}
    truth_by_k = {v["counter"]: v["speed_true"] for _, v in node.seen["DRIVE_TRUTH"]}
    ks = sorted(k for k in status if k in truth_by_k)[int(6.0 / 0.002):]
    err = [status[k]["omega_hat"] - truth_by_k[k] for k in ks]
    modes = [status[k]["mode"] for k in sorted(status)]
    switches = sum(1 for a, b in zip(modes, modes[1:]) if a == 0 and b == 1)
    n = int(1.0 / 0.002)
    windows = [(sum(e * e for e in err[j:j + n]) / n) ** 0.5 for j in range(0, len(err) - n + 1, n)]
    assert len(windows) >= 20, len(windows)
    return statistics.median(windows), set(modes), switches


def test_the_identified_configuration_runs_the_loop_as_the_true_one(bus_env, channel, procs, tmp_path):
    """Seed 1's motor: identify it, then 30 s of the loop on identified.yaml and 30 s on
    the same file with the true model (same drive): zero false alarms, the estimate's RMS
    (the median of 24 1 s windows each, after the first 6 s) at most 1.2x the true
    model's; then a disconnect is detected within 2 samples."""
    f = draw(1)
    drive, node = start_drive(procs, tmp_path, channel, {**plant_config(f), "drive": {"cmd_timeout_s": 0.1}})
    with node:
        # the config given to identify goes into identified.yaml under the identified core
        # keys: its 50 missing samples (100 ms, the drive's watchdog) let the two 30 s runs
        # ride out this VM's stalls, which are not what is compared
        code, log, out = identify(procs, node, tmp_path, channel)
        assert code == 0, log[-3000:]
        check_limits(node, 2.0, 12.0)
        res = json.loads((out / "identification.json").read_text())
        check_accuracy(res, f)
        check_outputs(res, out)
        ident = yaml.safe_load((out / "identified.yaml").read_text())
        assert ident["can"]["channel"] == channel and ident["loop"]["missing_limit"] == 50
        assert ident["core"]["model"]["R"] == pytest.approx(res["params"]["R"], rel=1e-5)
        # the true model under the same derived settings (observer gains, allowance, PI
        # gains): what is compared is the model identify found, not the defaults' observer
        # against the one it derived (k2 48.9 against 80: a smoother estimate)
        true_cfg = write_config(tmp_path, "true.yaml", deep_merge(ident, {"core": {"model": truth(f)}}))
        rms = {}
        for name, path in (("true", true_cfg), ("identified", out / "identified.yaml")):
            daemon = procs.start(SMOFC + ["run", "--config", str(path)], name=name)  # the file as it is
            wait_running(node, daemon)
            rms[name], modes, switches = _closed_loop(node, 30.0)
            assert switches == 0 and modes == {0}, (name, switches, modes)
            if name == "identified":
                node.clear()
                inj = subprocess.Popen(SMOFC + ["inject", "abrupt", "--can-channel", channel, "--no-confirm"],
                                       env=os.environ.copy())
                procs.procs.append(inj)
                node.pump(time.monotonic() + 2.0)
                assert inj.wait(10) == 0
                syncs = [v["counter"] for _, v in node.seen["SYNC"]]
                pos = {c: n for n, c in enumerate(syncs)}
                enc = [(v["counter"], v["speed_meas"]) for _, v in node.seen["DRIVE_ENCODER"] if v["counter"] in pos]
                first_bad = next(pos[c] for c, w in enc if w == 0.0)
                switched = [pos[v["counter"]] for _, v in node.seen["CTRL_STATUS"]
                            if v["counter"] in pos and v["mode"] == 1 and pos[v["counter"]] >= first_bad]
                assert switched and switched[0] - first_bad <= 2
            assert procs.stop(daemon) == 0
            node.pump(time.monotonic() + 0.5)
    print(f"estimate RMS over the bus, rpm: {rms}")
    assert rms["identified"] <= 1.2 * rms["true"], rms


def test_identify_with_the_daemon_running_is_refused_and_sends_nothing(bus_env, channel, procs, tmp_path):
    drive, node = start_drive(procs, tmp_path, channel, {"drive": {"cmd_timeout_s": 0.1}})
    daemon = start_daemon(procs, tmp_path, channel, {"loop": {"missing_limit": 10}})
    with node:
        wait_running(node, daemon)
        node.clear()
        cfg = write_config(tmp_path, "id.yaml", {"can": {"interface": "localbus", "channel": channel}})
        p = procs.start(SMOFC + ["identify", "--config", str(cfg), "--out", str(tmp_path / "o")], name="identify")
        while p.poll() is None:
            node.pump(time.monotonic() + 0.1)
        node.pump(time.monotonic() + 0.2)
        r = subprocess.CompletedProcess(p.args, p.returncode, "", open(p.log_path).read())
        assert_one_line_error(r, "another SYNC master is on the bus")
        # one master throughout: SYNC counters consecutive, one VOLTAGE_CMD per SYNC
        syncs = [v["counter"] for _, v in node.seen["SYNC"]]
        assert len(syncs) > 100 and all((b - a) % 65536 >= 1 for a, b in zip(syncs, syncs[1:]))
        assert len(set(syncs)) == len(syncs)
        assert len(node.seen["VOLTAGE_CMD"]) <= len(syncs) + 2
    assert not (tmp_path / "o").exists()


def test_a_limit_too_low_ends_with_a_reason_exit_1_and_0_v(bus_env, channel, procs, tmp_path):
    drive, node = start_drive(procs, tmp_path, channel)
    with node:
        for args, needle in ((["--max-current", "0.05"], "--max-current 0.05 A is too low"),
                             (["--max-speed", "100"], "--max-speed 100 rpm is too low")):
            node.clear()
            code, log, _out = identify(procs, node, tmp_path, channel, args, name="id" + args[1].replace(".", ""))
            lines = [ln for ln in log.strip().splitlines() if "error" in ln]
            assert code == 1 and len(lines) == 1 and needle in lines[0], log
            cmds = [v for _, v in node.seen["VOLTAGE_CMD"]]
            assert cmds and cmds[-1]["voltage"] == 0.0 and cmds[-1]["enable"] == 0
            check_limits(node, float(args[1]) if args[0] == "--max-current" else 2.0, 12.0)
    for args, needle in ((["--max-current", "-1"], "--max-current: -1 is out of range"),
                         (["--max-voltage", "30"], "--max-voltage: 30 is out of range")):
        r = run_cli(["identify", "--can-channel", channel, *args])
        assert_one_line_error(r, needle)


def test_sigterm_mid_run_stops_at_0_v_enable_off(bus_env, channel, procs, tmp_path):
    drive, node = start_drive(procs, tmp_path, channel)
    with node:
        cfg = write_config(tmp_path, "id.yaml", {"can": {"interface": "localbus", "channel": channel}})
        p = procs.start(SMOFC + ["identify", "--config", str(cfg), "--out", str(tmp_path / "o")], name="identify")
        assert node.wait_for("VOLTAGE_CMD", 10.0, pred=lambda v: v["enable"] == 1 and v["voltage"] != 0.0)
        node.pump(time.monotonic() + 1.0)
        os.kill(p.pid, signal.SIGTERM)
        assert wait_for(lambda: p.poll() is not None, 5.0)
        node.pump(time.monotonic() + 0.3)
        assert p.returncode == 1 and "interrupted by SIGTERM" in open(p.log_path).read()
        cmds = [v for _, v in node.seen["VOLTAGE_CMD"]]
        assert cmds[-1]["voltage"] == 0.0 and cmds[-1]["enable"] == 0


def test_sim_accepts_the_identified_configuration(tmp_path):
    """`smofc sim --config identified.yaml` runs the scenario on that core section."""
    from smofc.sim.scenario import load_scenario

    core = {"model": {"R": 1.2, "L": 0.012, "Kt": 0.07, "Kb": 0.07, "J": 7e-4, "B": 1.2e-4, "Tc": 0.022},
            "observer": {"k1": 9.0, "k2": 90.0, "max_unmodelled_accel": 22.0}, "fdi": {"cusum_drift_rpm": 0.9}}
    cfg = write_config(tmp_path, "identified.yaml", {"can": {"interface": "localbus", "channel": "x"}, "core": core})
    sc = load_scenario("fault-free", core=core)
    assert sc.core.model.R == 1.2 and sc.core.fdi.cusum_drift_rpm == 0.9 and sc.core.observer.k2 == 90.0
    r = run_cli(["sim", "fault-free", "--duration", "2", "--config", str(cfg), "--out", str(tmp_path / "s")])
    assert r.returncode == 0, r.stderr

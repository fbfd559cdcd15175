"""A new fault kind is one row of hw/faults.py FAULT_KINDS and one value in the DBC's two
fault value tables: a copy of this tree gets a throw-away kind that way and
nothing else, and then ``smofc inject`` offers it, the drive decodes and applies it from
FAULT_INJECT frames and reports it in DRIVE_HEARTBEAT, and ``smofc sim`` runs it."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import textwrap

import pytest

from tests.support.common import ROOT

#: computation only, no real-time process: scripts/test.sh runs these on both CPUs (-n 2)
pytestmark = pytest.mark.lockstep

ROW = '''    "square": KindSpec("square-wave offset: +magnitude_rpm, then -magnitude_rpm, each half_period_s long",
                       lambda f, ctx: (lambda t, w, m=f.params["magnitude_rpm"], hp=f.params["half_period_s"],
                                              t0=f.start: w + (m if int((t - t0) // hp) % 2 == 0 else -m)),
                       (ParamSpec("magnitude_rpm", "rpm", "offset", min=-1e5, max=1e5, default=20.0),
                        ParamSpec("half_period_s", "s", "half period", gt=0.0, max=1e4, default=0.5))),
'''

#: the drive's side in the copy: FAULT_INJECT frames for the new kind through the codec,
#: the DriveNode's assembler and the fault stage, then the heartbeat's fault_kind
DRIVE_SIDE = textwrap.dedent('''
    import json
    from hw.config import DriveConfig
    from hw.drive import DriveNode
    from hw.faults import FAULT_CODES
    from smofc_protocol.protocol import Codec, multiframe
    C = Codec()
    node = DriveNode(DriveConfig())
    def cycle(k):
        out = node.handle(C.encode("SYNC", counter=k), k * 0.002)
        node.handle(C.encode("VOLTAGE_CMD", voltage=6.0, counter=k, enable=1), k * 0.002 + 3e-4)
        node.poll(k * 0.002 + 3e-4)
        dec = dict(C.decode(m) if hasattr(m, "arbitration_id") else C.decode_frame(*m) for m in out)
        return dec["DRIVE_ENCODER"]["speed_meas"], node.io.plant.state.w * 30 / 3.141592653589793
    for k in range(400):
        cycle(k)
    for f in multiframe(C, "FAULT_INJECT", 3, {"kind": FAULT_CODES["square"], "delay": 0.0}, [40.0, 0.1]):
        node.handle(f, 400 * 0.002)
    rows = [cycle(k) for k in range(401, 600)]
    hb = [C.decode_frame(*m)[1] for m in node.heartbeat(1.2) if C.decode_frame(*m)[0] == "DRIVE_HEARTBEAT"]
    print(json.dumps({"rows": rows, "fault_kind": hb[0]["fault_kind"], "errors": C.errors,
                      "code": FAULT_CODES["square"]}))
''')


def _copy_tree(dst):
    files = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    for f in files:
        if f.startswith(("docs/", "tests/browser/")) or not (ROOT / f).is_file():
            continue
        (dst / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, dst / f)


def _add_kind(tree):
    faults = tree / "hw/faults.py"
    text = faults.read_text()
    anchor = '    "stuck": KindSpec('
    assert anchor in text
    faults.write_text(text.replace(anchor, ROW + anchor))
    dbc = tree / "smofc_protocol/imdu_template.dbc"
    text = dbc.read_text()
    n = text.count(' 7 "stuck" ;')
    assert n == 2, "the DBC's two fault value tables end with 7 stuck"
    dbc.write_text(text.replace(' 7 "stuck" ;', ' 7 "stuck" 8 "square" ;'))


def test_a_new_fault_kind_is_one_table_row_and_one_dbc_value(tmp_path):
    tree = tmp_path / "tree"
    _copy_tree(tree)
    _add_kind(tree)
    changed = sorted(str(p.relative_to(tree)) for p in tree.rglob("*") if p.is_file()
                     and (p.read_bytes() != (ROOT / p.relative_to(tree)).read_bytes()))
    assert changed == ["hw/faults.py", "smofc_protocol/imdu_template.dbc"]
    env = {**os.environ, "PYTHONPATH": str(tree)}
    run = lambda args, **kw: subprocess.run([sys.executable, *args], cwd=tree, env=env, capture_output=True,  # noqa: E731
                                            text=True, timeout=120, **kw)

    # smofc inject offers it with its parameters
    r = run(["-m", "smofc.cli", "inject", "square", "--help"])
    assert r.returncode == 0 and "--magnitude-rpm" in r.stdout and "--half-period-s" in r.stdout, r.stderr

    # the drive: decoded (no codec error), applied to speed_meas, reported in the heartbeat
    r = run(["-c", DRIVE_SIDE])
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["code"] == 8 and d["fault_kind"] == 8 and not any(d["errors"].values()), d
    offsets = [m - w for m, w in d["rows"]]
    # +40 rpm for 0.1 s, then -40: within two encoder counts (0.75 rpm each at 2 ms)
    # and the fixed-window lag of a ~0 rpm/s hold
    assert all(abs(o - 40.0) < 2.0 for o in offsets[5:45]) and all(abs(o + 40.0) < 2.0 for o in offsets[55:95]), (
        offsets[:100]
    )

    # smofc sim runs it from --set keys (its parameters and their defaults from the row)
    out = tmp_path / "sim"
    r = run(["-m", "smofc.cli", "sim", "fault-free", "--set", "fault.kind=square", "--set", "fault.at_s=5",
             "--set", "fault.half_period_s=1", "--duration", "8", "--out", str(out)])
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["fault_at_s"] == 5.0 and s["false_alarms"] == 0 and s["detected_at_s"] is not None
    with open(out / "signals.csv") as f:
        rows = [(float(x["t"]), float(x["w_meas"]) - float(x["w_true"])) for x in csv.DictReader(f)]
    late = [o for t, o in rows if 5.2 <= t < 5.9]
    early = [o for t, o in rows if 6.2 <= t < 6.9]
    # magnitude 20 rpm (the row's default) then -20 (encoder quantisation 0.75 rpm)
    assert all(abs(o - 20.0) < 2.0 for o in late) and all(abs(o + 20.0) < 2.0 for o in early)

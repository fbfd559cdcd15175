"""``smofc view FILE.rrd``: open a recording in the Rerun viewer."""

from __future__ import annotations

import os
from pathlib import Path

from smofc_common.cli import fail


def add_parser(sub) -> None:
    p = sub.add_parser("view", help="open a recording (.rrd) in the Rerun viewer",
                       description="Open a recording made with --rerun save=FILE.rrd in the Rerun viewer "
                                   "(native; --web serves the web viewer on 127.0.0.1 instead).")
    p.add_argument("file", metavar="FILE.rrd")
    p.add_argument("--web", action="store_true", help="serve the web viewer (http://127.0.0.1:9090) instead")
    p.add_argument("--bind", default="127.0.0.1", help="address the web viewer binds (default 127.0.0.1)")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from smofc_daemon.telemetry.rerun_sink import WEB_PORT, rerun_executable

    path = Path(args.file)
    if not path.is_file():
        fail("smofc view", f"{args.file}: no such file")
    with open(path, "rb") as f:
        if f.read(4) != b"RRF2":
            fail("smofc view", f"{args.file}: not a Rerun recording (.rrd)")
    cmd = [rerun_executable()]
    if args.web:
        cmd += ["--web-viewer", "--bind", args.bind, "--web-viewer-port", str(WEB_PORT)]
    os.execv(cmd[0], cmd + [str(path)])  # the viewer replaces us: its exit code is ours
    return 0

"""``quadmpc view FILE.rrd``: a saved recording in Rerun's native viewer, or served to a
browser."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from quadmpc.errors import QuadmpcError
from quadmpc.sim.cli._common import (
    add_serve_options,
    announcer,
    keep_serving,
    serve_options_of,
    start_server,
)
from quadmpc.sim.output.serve import check_recording, rerun_executable


def add_parser(sub: Any) -> None:
    """The ``view`` command's parser."""
    view = sub.add_parser(
        "view",
        help="open a saved recording (.rrd) in Rerun's viewer, or serve it to a browser",
        description="Open FILE.rrd in Rerun's native viewer, or with --serve host Rerun's web "
        "viewer for it until Ctrl-C (or --serve-for) and print the URL to open.",
    )
    view.add_argument("file", type=Path, metavar="FILE.rrd", help="a Rerun recording")
    add_serve_options(
        view, "serve the web viewer on PORT (default: 9090) instead of opening a window"
    )


def cmd_view(args: argparse.Namespace) -> int:
    """``quadmpc view FILE.rrd [--serve PORT]``: the native viewer, or the web viewer."""
    check_recording(args.file)
    serve = serve_options_of(args)
    if serve is None:
        import subprocess

        # imported on use, for import cost: mujoco, rerun
        from quadmpc.sim.output.recorder import _has_display

        if not _has_display():
            raise QuadmpcError(
                "view: no display (DISPLAY/WAYLAND_DISPLAY unset) for the native viewer; "
                "use --serve to watch it in a browser"
            )
        return subprocess.call([str(rerun_executable()), str(args.file)])
    server = start_server(serve, args.file)
    try:
        return keep_serving(server, serve, 0, str(args.file), announcer(serve))
    finally:
        server.stop()

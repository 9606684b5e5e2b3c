"""``morph-warp view``: open a ``.rrd`` recording in the rerun viewer."""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

HELP = "open a .rrd recording (e.g. from train --rerun) in the rerun viewer"


def add_parser(sub) -> None:
    p = sub.add_parser("view", help=HELP, description=HELP + ". Runs the `rerun` executable of the rerun-sdk package.")
    p.add_argument("file", metavar="FILE.rrd", help="the recording to open")
    p.set_defaults(func=run)


def viewer_command(path) -> list[str]:
    """The command line that opens ``path`` in the viewer: the ``rerun`` executable installed beside
    this Python (a virtual environment's ``bin``), else the one on ``PATH``, else ``python -m rerun``."""
    for candidate in (Path(sys.executable).with_name("rerun"), Path(sys.executable).with_name("rerun.exe")):
        if candidate.is_file():
            return [str(candidate), str(path)]
    found = shutil.which("rerun")
    return [found, str(path)] if found else [sys.executable, "-m", "rerun", str(path)]


def run(args) -> int:
    import subprocess

    from morph_warp.errors import InputError

    path = Path(args.file)
    if not path.is_file():
        raise InputError(path, "no such file" if not path.exists() else "not a file")
    if path.suffix != ".rrd":
        raise InputError(path, "not a .rrd recording")
    if not has_display():
        raise InputError(path, "no display to open the viewer on (neither DISPLAY nor WAYLAND_DISPLAY is set); copy the "
                               "file to a machine with one and run `rerun FILE.rrd` there (pip install rerun-sdk)")
    return subprocess.call(viewer_command(path))


def has_display(environ=None, platform: str | None = None) -> bool:
    """Whether a native viewer window can open: always on Windows and macOS, on Linux and other Unixes only with an X11
    or Wayland display named in the environment."""
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if platform.startswith("win") or platform == "darwin":
        return True
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))

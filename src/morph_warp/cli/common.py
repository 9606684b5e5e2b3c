"""Arguments and helpers shared by several commands."""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's formatter that appends "(default: X)" to a flag's help, except where that says nothing or says it
    twice: a required flag, a default of None, a help text that already names its default."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.required or action.default is None or action.default is argparse.SUPPRESS or "default" in text:
            return text
        return super()._get_help_string(action)


def add_input_arguments(parser) -> None:
    """--format and --fps, for commands that read motion files."""
    parser.add_argument(
        "--format",
        default=None,
        help="input format, overriding auto-detection: humanml3d (joints .npy, T x 22 x 3, Y-up), mdm "
        "(MDM results.npy), features263 (HumanML3D 263-d features .npy), amass (SMPL .npz), ours "
        "(morph-warp .npz), bvh",
    )
    parser.add_argument(
        "--fps",
        type=float,
        default=None,
        help="frame rate of the input, overriding the file's own (HumanML3D/MDM files carry none: 20 is assumed)",
    )


def expand_inputs(paths) -> list[Path]:
    """Files named on the command line, with directories expanded to the motion files inside them."""
    from morph_warp.errors import InputError

    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(q for q in p.rglob("*") if q.suffix.lower() in (".npy", ".npz", ".bvh") and q.is_file())
            if not found:
                raise InputError(p, "directory holds no .npy, .npz or .bvh files")
            out += found
        elif not p.exists():
            raise InputError(p, "no such file")
        else:
            out.append(p)
    return out


def progress(iterable, total: int, desc: str, min_items: int = 8):
    """A tqdm progress bar on stderr when there are at least ``min_items`` items."""
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="clip", file=sys.stderr, disable=total < min_items, leave=False)


def check_writable(path, flag: str, directory: bool = False) -> None:
    """Refuse, before any work, an output that could not be written: InputError (exit 2) naming ``flag``.

    ``path`` is a file to be written (``directory``: a folder to write files into); missing folders on its way are
    fine (they are created when it is written), but the nearest existing one must be a folder that accepts a new file
    (tried with a temporary file, removed at once: permissions, read-only and virtual file systems all show there)."""
    from morph_warp.errors import InputError

    path = Path(path)
    if path.exists() and (path.is_dir() != directory):
        raise InputError(path, f"{flag}: {'is not a directory' if directory else 'is a directory'}")
    folder = path if directory and path.exists() else path.parent
    while not folder.exists():
        if folder.is_symlink():
            raise InputError(path, f"{flag}: {folder} is a link to nothing")
        folder = folder.parent
    if not folder.is_dir():
        raise InputError(path, f"{flag}: {folder} is not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=".morph-warp-write-check.", dir=folder)
    except OSError as err:
        raise InputError(path, f"{flag}: cannot write in {folder} ({err.strerror or err})") from None
    os.close(fd)
    os.unlink(probe)

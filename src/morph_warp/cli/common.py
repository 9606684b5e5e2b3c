"""Arguments and helpers shared by several commands."""

from __future__ import annotations

import sys
from pathlib import Path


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

"""Reading and writing motion files, with format detection.

Every reader returns ``Motion`` objects in morph-warp's conventions: Z-up metres, SMPL joint order,
``fps`` set, ``name``, ``condition`` and ``source = {"path", "format", "fps_in", ...}``. Every problem
with a file raises ``morph_warp.errors.InputError(path, "one-line problem")``.

Formats (``FORMATS``):

============  ====================================================  ==========  ======
name          contents                                              fps         write
============  ====================================================  ==========  ======
humanml3d     ``.npy`` float (T, 22, 3) joints, Y-up metres          20 default  yes
features263   ``.npy`` float (T, 263) HumanML3D features             20 default  no
mdm           ``.npy`` pickled dict with ``motion`` (N, 22, 3, T)    20 default  no
amass         ``.npz`` with ``poses`` (T, 72|156|165), ``trans``     in file     no
ours          ``.npz`` with ``format = "morph-warp-motion"``          in file     yes
bvh           ``.bvh`` text, SMPL skeleton, Y-up centimetres        in file     yes
refined       ``.npz`` with ``format = "morph-warp-refined"``         in file     no
============  ====================================================  ==========  ======

``fps=`` states the frame rate of the file's frames and overrides the file's own value; it never
resamples (use ``morph_warp.motion.resample.resample`` for that).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from morph_warp.errors import InputError
from morph_warp.motion.formats import amass, bvh, features263, humanml3d, mdm, ours, refined
from morph_warp.motion.formats._common import DAMAGED_FILE_ERRORS
from morph_warp.motion.formats.safe_pickle import load_untrusted_npy, read_npy_header
from morph_warp.motion.motion import Motion


@dataclass(frozen=True)
class FormatSpec:
    """One file format: its name, usual extensions, reader and (optional) writer."""

    name: str
    extensions: tuple
    description: str
    read: Callable[..., list]
    write: Callable[..., Path] | None = None


FORMATS: dict[str, FormatSpec] = {
    spec.name: spec
    for spec in (
        FormatSpec(
            "humanml3d", (".npy",), "HumanML3D/MoMask joints (T, 22, 3), Y-up, 20 fps", humanml3d.read, humanml3d.write
        ),
        FormatSpec("features263", (".npy",), "HumanML3D 263-d features (T, 263), 20 fps", features263.read),
        FormatSpec("mdm", (".npy",), "MDM results.npy (pickled dict, read with an allow-list)", mdm.read),
        FormatSpec("amass", (".npz",), "AMASS-style SMPL parameters (poses, trans, mocap_framerate)", amass.read),
        FormatSpec("ours", (".npz",), "morph-warp motion file (versioned npz, many clips)", ours.read, ours.write),
        FormatSpec("bvh", (".bvh",), "BVH on the SMPL skeleton, Y-up centimetres", bvh.read, bvh.write),
        FormatSpec("refined", (".npz",), "morph-warp refine output (the selected motion of each clip)", refined.read),
    )
}

# the format a writer uses for an extension when none is named
_WRITE_DEFAULTS = {".npz": "ours", ".npy": "humanml3d", ".bvh": "bvh"}
_NPY_MAGIC = b"\x93NUMPY"
_ZIP_MAGIC = b"PK\x03\x04"


def _check_format_name(path, name: str) -> FormatSpec:
    spec = FORMATS.get(str(name).lower())
    if spec is None:
        raise InputError(path, f"unknown format '{name}' (known: {', '.join(FORMATS)})")
    return spec


def detect_format(path) -> str:
    """The format name of a motion file, from its content (and extension where content is ambiguous).

    ``.npy``: a pickled dict with ``motion`` -> "mdm"; a float (T, 22, 3) array -> "humanml3d";
    (T, 263) -> "features263". ``.npz``: ``format == "morph-warp-motion"`` -> "ours"; ``poses`` and
    ``trans`` -> "amass". BVH text -> "bvh".

    Raises:
        InputError: missing or unreadable file, or contents matching no format.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(path, "no such file" if not p.exists() else "not a regular file")
    try:
        with open(p, "rb") as fh:
            head = fh.read(16)
    except OSError as err:
        raise InputError(path, f"unreadable file ({err.strerror or err})") from None
    if head.startswith(_NPY_MAGIC):
        return _detect_npy(path)
    if head.startswith(_ZIP_MAGIC):
        return _detect_npz(path)
    if head.lstrip().upper().startswith(b"HIERARCHY") or p.suffix.lower() == ".bvh":
        return "bvh"
    if p.suffix.lower() in (".npy", ".npz"):
        raise InputError(path, f"not a valid {p.suffix.lower()} file (bad header)")
    raise InputError(path, f"unrecognised motion file (known formats: {', '.join(FORMATS)})")


def _detect_npy(path) -> str:
    try:
        with open(path, "rb") as fh:
            shape, _, dtype = read_npy_header(fh, path)
    except (ValueError, *DAMAGED_FILE_ERRORS) as err:
        raise InputError(path, f"not a readable .npy file ({err})") from None
    if dtype.hasobject:
        data = load_untrusted_npy(path)
        if isinstance(data, dict) and "motion" in data:
            return "mdm"
        raise InputError(path, "pickled .npy that is not an MDM results dict (no 'motion' key)")
    if dtype.kind not in "fiu":
        raise InputError(path, f"unrecognised .npy array of dtype {dtype}")
    if len(shape) == 3 and shape[1:] == (22, 3):
        return "humanml3d"
    if len(shape) == 2 and shape[1] == features263.FEATURE_SIZE:
        return "features263"
    raise InputError(path, f"unrecognised .npy array shape {shape} (expected (T, 22, 3) joints or (T, 263) features)")


def _detect_npz(path) -> str:
    with ours.open_npz(path) as npz:
        keys = set(npz.files)
        tag = str(npz["format"]) if "format" in keys and npz["format"].dtype.kind == "U" else None
    if tag == refined.FORMAT_TAG:
        return "refined"
    if tag == ours.FORMAT_TAG:
        return "ours"
    if {"poses", "trans"} <= keys:
        return "amass"
    raise InputError(path, f"unrecognised .npz contents (keys: {', '.join(sorted(keys)) or 'none'})")


def read_motions(path, format: str | None = None, fps: float | None = None) -> list[Motion]:
    """Read every clip of a motion file.

    Args:
        path: the file.
        format: a name in ``FORMATS``; detected from the file when None (an explicit name wins).
        fps: frame rate of the file's frames; overrides the file's value (required for AMASS files
            without ``mocap_framerate``). Does not resample.

    Returns:
        A list of Motions (Z-up metres, SMPL order, fps, name, condition, source).

    Raises:
        InputError: unknown format, unreadable/truncated file, bad shapes, NaN/Inf, zero frames,
            missing fps, disallowed pickle content.
    """
    p = Path(path)
    if format is not None:
        spec = _check_format_name(path, format)
        if not p.is_file():
            raise InputError(path, "no such file" if not p.exists() else "not a regular file")
    else:
        spec = FORMATS[detect_format(path)]
    return spec.read(p, fps=fps)


def write_motions(path, motions, format: str | None = None, **options) -> Path:
    """Write clips to a file.

    Args:
        path: destination; the format follows its extension (``.npz`` -> ours, ``.npy`` ->
            humanml3d, ``.bvh`` -> bvh) unless ``format`` names one.
        motions: a Motion or a list of Motions (humanml3d and bvh hold exactly one).
        format: a writable name in ``FORMATS``.
        **options: passed to the writer (bvh: ``order="ZXY"``).

    Returns:
        The written path. Files are written atomically (temporary file, then ``os.replace``).
    """
    if isinstance(motions, Motion):
        motions = [motions]
    motions = list(motions)
    if format is None:
        name = _WRITE_DEFAULTS.get(Path(path).suffix.lower())
        if name is None:
            known = ", ".join(_WRITE_DEFAULTS)
            raise InputError(path, f"cannot tell the format from the extension; use one of {known}")
    else:
        name = format
    spec = _check_format_name(path, name)
    if spec.write is None:
        writable = ", ".join(n for n, s in FORMATS.items() if s.write is not None)
        raise InputError(path, f"format '{spec.name}' cannot be written (writable: {writable})")
    return spec.write(Path(path), motions, **options)


__all__ = ["FORMATS", "FormatSpec", "detect_format", "read_motions", "write_motions"]
